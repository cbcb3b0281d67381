// Jobs: one made from the photo and the settings, followed live, cancelled, deleted, opened
// again, named; the page cleared for the next sitter.

import { $, state } from "./state.js";
import { api, apiJson, apiUrl, postJson } from "./api.js";
import { clearError, showError } from "./words.js";
import { fillForm, formEntries } from "./form.js";
import { clearPhoto, setPhoto, stopWebcam } from "./photo.js";
import { renderGallery, select } from "./gallery.js";
import { stopAnimation } from "./preview.js";
import { loadJobs, markCurrentJob } from "./history.js";

export async function generate() {
  if (!state.file) return;
  clearError();
  const form = new FormData();
  form.append("photo", state.file, state.fileName || "photo");
  for (const [name, value] of formEntries()) form.append(name, value);
  if ($("sitter-name").value.trim()) form.append("name", $("sitter-name").value.trim());
  $("generate").disabled = true;
  showProgress({ state: "queued", message: "Uploading and checking the photo (queued while the server is busy)", done: 0, total: 1 });
  try {
    const job = await apiJson("/api/jobs", { method: "POST", body: form });
    state.photoJob = job.id; // the photo shown is this job's already
    openJob(job);
  } catch (err) {
    $("progress").hidden = true;
    const hints = { 400: "Try another photo file (JPEG or PNG).", 413: "Try a smaller photo, or a JPEG.", 503: "Try again in a minute." };
    showError(err.message, hints[err.status] || "");
  } finally {
    $("generate").disabled = false;
  }
}

function showProgress(job) {
  const box = $("progress");
  box.hidden = false;
  const share = job.state === "done" ? 1 : (job.done + (job.stage === "variants" ? 0.5 : 0)) / Math.max(1, job.total);
  $("progress-fill").style.width = `${Math.round(Math.min(1, share) * 100)}%`;
  $("progress-text").textContent = job.message;
  const working = job.state === "queued" || job.state === "running";
  box.classList.toggle("working", working);
  $("cancel-job").hidden = !working;
  // only a job the server has (not the upload in flight, which has no id yet)
  $("delete-job").hidden = working || !job.id;
}

// Photos of people: a person can remove theirs, and everything made from it, from the server.
export async function deleteJob() {
  const job = state.job;
  if (!job || !window.confirm(`Delete this job (${job.photo_name}), its photo and its curves from the server? This cannot be undone.`)) {
    return;
  }
  try {
    await api(`/api/jobs/${job.id}`, { method: "DELETE" });
  } catch (err) {
    showError(err.message);
    return;
  }
  // its photo is gone from the server: not kept in the page to upload again
  clearJob({ photo: true });
  loadJobs();
}

// The job off the page (it stays on the server): its gallery, preview and progress, the
// error, ?job= in the address; with photo, the sitter's photo and name too.
export function clearJob({ photo = false } = {}) {
  if (state.events) {
    state.events.close();
    state.events = null;
  }
  stopAnimation();
  state.job = null;
  state.selected = null;
  state.plan = null;
  state.confirming = null;
  for (const id of ["gallery-card", "viewer", "progress", "delete-job", "save-name"]) $(id).hidden = true;
  // nothing of it left in the page, hidden or not: its curves, its framed photo
  $("gallery").replaceChildren();
  $("gallery-info").textContent = "";
  for (const id of ["viewer-photo", "viewer-curve"]) $(id).removeAttribute("src");
  clearError();
  if (photo) {
    clearPhoto();
    $("sitter-name").value = "";
  }
  const query = new URLSearchParams(window.location.search);
  query.delete("job");
  const search = query.toString();
  history.replaceState(null, "", window.location.pathname + (search ? `?${search}` : ""));
  markCurrentJob();
}

// The next visitor finds the page as the first one did: no photo, gallery, name or address of
// the last sitter's job (nothing is deleted: the job stays in the list and on the server).
export function nextSitter() {
  stopWebcam();
  clearJob({ photo: true });
  $("day-report").hidden = true;
  loadJobs(0);
  window.scrollTo({ top: 0 });
}

// The buttons of the sitter's job: "Next sitter", and the name saved for the open job.
export function setupJobs() {
  $("next-sitter").addEventListener("click", nextSitter);
  $("sitter-name").addEventListener("input", showJobName);
  $("sitter-name").addEventListener("keydown", (event) => {
    if (event.key === "Enter" && !$("save-name").hidden) renameJob();
  });
  $("save-name").addEventListener("click", renameJob);
}

// The open job's name or ticket, given or changed afterwards (the field shows the open job's).
export function showJobName() {
  const job = state.job;
  $("save-name").hidden = !job || ($("sitter-name").value.trim() || null) === (job.name || null);
}

export async function renameJob() {
  const job = state.job;
  if (!job) return;
  try {
    const renamed = await apiJson(`/api/jobs/${job.id}`, {
      method: "PATCH",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ name: $("sitter-name").value.trim() || null }),
    });
    if (state.job && state.job.id === renamed.id) state.job.name = renamed.name;
    $("sitter-name").value = renamed.name || "";
    showJobName();
    loadJobs();
  } catch (err) {
    showError(err.message);
  }
}

export async function cancelJob() {
  const job = state.job;
  if (!job) return;
  const button = $("cancel-job");
  button.disabled = true;
  try {
    // the job's events then say it was cancelled
    await postJson(`/api/jobs/${job.id}/cancel`, {});
  } catch (err) {
    if (err.status !== 409) showError(err.message); // 409: it had just ended
  } finally {
    button.disabled = false;
  }
}

export function openJob(job) {
  if (state.events) {
    state.events.close();
    state.events = null;
  }
  state.job = job;
  state.selected = null;
  state.plan = null;
  stopAnimation();
  $("viewer").hidden = true;
  const query = new URLSearchParams(window.location.search);
  query.set("job", job.id);
  history.replaceState(null, "", `${window.location.pathname}?${query}`);
  fillForm(job.params);
  $("sitter-name").value = job.name || "";
  showJobName();
  if (state.photoJob !== job.id) restorePhoto(job);
  markCurrentJob();
  renderJob();
  if (job.state === "queued" || job.state === "running") follow(job.id);
  else if (job.chosen) select(job.chosen);
}

async function restorePhoto(job) {
  try {
    const response = await api(`/api/jobs/${job.id}/photo`);
    const blob = await response.blob();
    if (!state.job || state.job.id !== job.id) return; // another job was opened meanwhile
    // the job's own error (why it failed, what to do) stays on the page
    setPhoto(blob, job.photo_name || "photo", { keepError: true });
    state.photoJob = job.id;
  } catch (err) {
    // its photo is gone (a damaged folder): the job is still shown; a new upload works
  }
}

// live progress: the server sends the job each time it changes, and closes after it ends
function follow(jobId) {
  const events = new EventSource(apiUrl(`/api/jobs/${jobId}/events`));
  state.events = events;
  events.addEventListener("job", (event) => {
    const job = JSON.parse(event.data);
    if (!state.job || state.job.id !== job.id) return;
    state.job = job;
    renderJob();
    if (job.state === "done" || job.state === "error") {
      events.close();
      state.events = null;
      loadJobs();
    }
  });
  events.onerror = () => {
    // EventSource reconnects by itself; if the job ended meanwhile, fetch it once
    if (events.readyState === EventSource.CLOSED) {
      apiJson(`/api/jobs/${jobId}`).then((job) => {
        if (state.job && state.job.id === job.id) {
          state.job = job;
          renderJob();
        }
      });
    }
  };
}

function renderJob() {
  const job = state.job;
  showProgress(job);
  if (job.state === "error") {
    $("progress").hidden = true; // the error box says it
    showError(job.message, job.hint);
  } else {
    clearError();
  }
  $("gallery-card").hidden = job.state !== "done";
  if (job.state === "done") renderGallery();
}
