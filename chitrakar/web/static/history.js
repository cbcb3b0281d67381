// Earlier jobs: the list, newest first, a page at a time, each opened again with a click;
// hidden from the sitter's screen in sitter view; the day's photos deleted by the operator.

import { $, state } from "./state.js";
import { apiJson, apiUrl, postJson } from "./api.js";
import { plural, showError } from "./words.js";
import { clearJob, openJob } from "./jobs.js";

// Jobs a page of the list shows.
export const PAGE_JOBS = 12;
const SITTER_VIEW = "chitrakar-sitter-view";
let offset = 0; // the first job of the page shown

export function markCurrentJob() {
  for (const item of document.querySelectorAll("#jobs .job")) {
    item.classList.toggle("current", state.job !== null && item.dataset.job === state.job.id);
  }
}

// Sitter view: the screen shows the current job only, never the earlier sitters' photos.
// The operator sets it; this browser remembers it.
export function sitterView() {
  return localStorage.getItem(SITTER_VIEW) === "1";
}

function showSitterView(on) {
  $("sitter-view").checked = on;
  document.body.classList.toggle("sitter-view", on);
  if (on) $("history").hidden = true;
}

export function setupHistory() {
  showSitterView(sitterView());
  $("sitter-view").addEventListener("change", () => {
    const on = $("sitter-view").checked;
    if (on) localStorage.setItem(SITTER_VIEW, "1");
    else localStorage.removeItem(SITTER_VIEW);
    showSitterView(on);
    if (!on) loadJobs();
  });
  $("jobs-newer").addEventListener("click", () => loadJobs(Math.max(0, offset - PAGE_JOBS)));
  $("jobs-older").addEventListener("click", () => loadJobs(offset + PAGE_JOBS));
  $("delete-day").addEventListener("click", deleteDay);
}

// What the robot's queue says of the job (waiting, drawing, drawn, stopped), as the list
// shows it: filled in by the robot's part of the page; "" while it says nothing.
export function drawingState(job) {
  return "";
}

function status(job) {
  if (job.state === "done") {
    return job.chosen ? `variant ${job.chosen} chosen` : plural(job.variants.length, "variant");
  }
  if (job.state === "error") return job.error_type === "cancelled" ? "cancelled" : "failed";
  return "in progress";
}

function jobItem(job) {
  const item = document.createElement("button");
  item.type = "button";
  item.className = "job";
  item.dataset.job = job.id;
  const shown = job.chosen || (job.variants.length ? job.variants[0].index : null);
  if (shown) {
    const img = document.createElement("img");
    img.src = apiUrl(`/api/jobs/${job.id}/variants/${shown}/curve.svg`);
    img.alt = "";
    img.loading = "lazy";
    item.append(img);
  } else {
    const blank = document.createElement("span");
    blank.className = "blank";
    blank.textContent = job.state === "error" ? "!" : "…";
    item.append(blank);
  }
  const text = document.createElement("span");
  text.className = "job-text";
  const name = document.createElement("strong");
  name.className = "job-name";
  name.textContent = job.name || job.photo_name;
  const when = new Date(job.created).toLocaleString();
  const details = document.createElement("span");
  details.textContent = [job.name ? job.photo_name : null, when, status(job)]
    .filter(Boolean).join(" · ");
  text.append(name, details);
  // the robot's queue fills this in (drawingState); empty until it says something
  const drawing = document.createElement("span");
  drawing.className = "job-drawing";
  drawing.textContent = drawingState(job);
  drawing.hidden = !drawing.textContent;
  text.append(drawing);
  item.append(text);
  item.addEventListener("click", async () => {
    try {
      openJob(await apiJson(`/api/jobs/${job.id}`));
      window.scrollTo({ top: 0, behavior: "smooth" });
    } catch (err) {
      showError(err.message);
    }
  });
  return item;
}

export async function loadJobs(from = offset) {
  if (sitterView()) {
    $("history").hidden = true; // nobody's photo but the current sitter's on this screen
    return;
  }
  let page;
  try {
    page = await apiJson(`/api/jobs?offset=${from}&limit=${PAGE_JOBS}`);
  } catch (err) {
    return;
  }
  if (page.jobs.length === 0 && from > 0 && page.total > 0) {
    // the last page emptied (deleted meanwhile): the one before it
    return loadJobs(Math.max(0, Math.floor((page.total - 1) / PAGE_JOBS) * PAGE_JOBS));
  }
  if (sitterView()) return; // turned on while the list was asked for
  offset = from;
  $("jobs").replaceChildren(...page.jobs.map(jobItem));
  $("history").hidden = page.total === 0;
  const last = from + page.jobs.length;
  $("jobs-page").textContent = page.total > PAGE_JOBS
    ? `${from + 1}–${last} of ${page.total.toLocaleString()}`
    : plural(page.total, "portrait");
  $("jobs-newer").hidden = from === 0;
  $("jobs-older").hidden = last >= page.total;
  markCurrentJob();
}

function names(jobs) {
  const shown = jobs.slice(0, 5).map((j) => j.name || j.photo_name);
  return shown.join(", ") + (jobs.length > 5 ? ` and ${jobs.length - 5} more` : "");
}

// The operator's end of the day: today's photos and curves deleted, except any being drawn
// or waiting for the robot; the page says which went and which stayed.
export async function deleteDay() {
  if (!window.confirm("Delete every portrait made today, its photo and its curves, from the server? " +
    "Portraits being drawn or waiting for the robot are kept. This cannot be undone.")) {
    return;
  }
  const report = $("day-report");
  let done;
  try {
    done = await postJson("/api/jobs/delete-day", { confirm: true });
  } catch (err) {
    showError(err.message);
    return;
  }
  let text = `Deleted ${plural(done.deleted.length, "portrait")} of ${done.day}` +
    (done.deleted.length ? ` (${names(done.deleted)})` : "") + ".";
  if (done.kept.length) {
    text += ` Kept ${plural(done.kept.length, "portrait")} for now (${names(done.kept)}: ${done.kept[0].reason}).`;
  }
  report.textContent = text;
  report.hidden = false;
  if (state.job && done.deleted.some((j) => j.id === state.job.id)) clearJob({ photo: true });
  loadJobs(0);
}
