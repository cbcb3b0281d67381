// Chitrakar Studio's page: photo -> job with live progress -> gallery -> choice -> preview,
// downloads and the robot. Plain JavaScript, no build step; the API is /api/* (see app.py).
"use strict";

const $ = (id) => document.getElementById(id);

const state = {
  token: null,
  info: null,
  file: null, // the photo to upload (a File, or the camera's Blob)
  fileName: "",
  fileUrl: null,
  job: null,
  selected: null, // variant index shown large
  plan: null,
  events: null,
  anim: null,
  robotTimer: null,
};

// ---- talking to the server ---------------------------------------------------------------

class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

// URLs the browser fetches by itself (img, EventSource, download links) carry the token in
// the query; fetch() sends it as a header.
function apiUrl(path) {
  const url = new URL(path, window.location.origin);
  if (state.token) url.searchParams.set("token", state.token);
  return url.pathname + url.search;
}

async function api(path, options = {}) {
  const headers = new Headers(options.headers || {});
  if (state.token) headers.set("Authorization", `Bearer ${state.token}`);
  let response;
  try {
    response = await fetch(path, { ...options, headers });
  } catch (err) {
    throw new ApiError(0, "The server did not answer. Is chitrakar serve still running?");
  }
  if (response.status === 401) showTokenNeeded();
  if (!response.ok) {
    let detail = `${response.status} ${response.statusText}`;
    try {
      const body = await response.json();
      if (body && body.detail) detail = typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail);
    } catch (err) {
      // not JSON: keep the status line
    }
    throw new ApiError(response.status, detail);
  }
  return response;
}

async function apiJson(path, options) {
  return (await api(path, options)).json();
}

function postJson(path, body) {
  return apiJson(path, {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body),
  });
}

function readToken() {
  const fromHash = new URLSearchParams(window.location.hash.slice(1)).get("token");
  const query = new URLSearchParams(window.location.search);
  const token = fromHash || query.get("token");
  if (token) {
    sessionStorage.setItem("chitrakar-token", token);
    // keep it out of the address bar, the history and screenshots
    query.delete("token");
    const search = query.toString();
    history.replaceState(null, "", window.location.pathname + (search ? `?${search}` : ""));
  }
  return token || sessionStorage.getItem("chitrakar-token");
}

function showTokenNeeded() {
  $("token-wrong").hidden = !state.token; // one was given, and refused
  $("token-needed").hidden = false;
  $("main").hidden = true;
}

// ---- words and numbers -------------------------------------------------------------------

function plural(count, word) {
  return `${count.toLocaleString()} ${word}${count === 1 ? "" : "s"}`;
}

function clock(seconds) {
  const s = Math.max(0, Math.floor(seconds));
  const h = Math.floor(s / 3600);
  const m = Math.floor((s % 3600) / 60);
  const ss = String(s % 60).padStart(2, "0");
  return h ? `${h}:${String(m).padStart(2, "0")}:${ss}` : `${m}:${ss}`;
}

function minutes(seconds) {
  if (seconds == null) return "?";
  return seconds >= 60 ? `${(seconds / 60).toFixed(1)} min` : `${seconds.toFixed(0)} s`;
}

function showError(message, hint) {
  $("error-text").textContent = message;
  $("error-hint").textContent = hint || "";
  $("error").hidden = false;
}

function clearError() {
  $("error").hidden = true;
}

function fillSelect(select, values, chosen, label) {
  select.replaceChildren();
  for (const value of values) {
    const option = document.createElement("option");
    option.value = String(value);
    option.textContent = label(value);
    option.selected = value === chosen;
    select.append(option);
  }
}

// The form's labels, choices, defaults and limits, as the server's table has them (/api/info).
function setupForm(fields) {
  for (const span of document.querySelectorAll("[data-field]")) {
    const field = fields[span.dataset.field];
    if (field) span.textContent = field.label;
  }
  const frame = fields.frame;
  fillSelect($("frame"), frame.choices, frame.default,
    (value) => frame.choice_labels[frame.choices.indexOf(value)]);
  for (const [id, name] of [["max-size", "max_size"], ["seed", "seed"], ["person", "person"]]) {
    const field = fields[name];
    if (field.min !== null) $(id).min = String(field.min);
    if (field.max !== null && field.max <= Number.MAX_SAFE_INTEGER) $(id).max = String(field.max);
    if (field.default !== null) $(id).value = String(field.default);
  }
}

// ---- the photo ---------------------------------------------------------------------------

function setPhoto(blob, name, { keepError = false } = {}) {
  if (!keepError) clearError();
  const limit = state.info ? state.info.limits.upload_bytes : 25 * 2 ** 20;
  if (blob.size > limit) {
    // the photo shown before is not the one chosen now: Generate must not send it
    clearPhoto();
    showError(`The photo is larger than ${Math.round(limit / 2 ** 20)} MB; use a smaller one.`);
    return;
  }
  if (state.fileUrl) URL.revokeObjectURL(state.fileUrl);
  state.file = blob;
  state.fileName = name;
  state.fileUrl = URL.createObjectURL(blob);
  $("photo-preview").src = state.fileUrl;
  $("photo-preview").hidden = false;
  $("drop-text").hidden = true;
  $("photo-name").textContent = name;
  $("change-photo").hidden = false;
  $("generate").disabled = false;
}

function clearPhoto() {
  if (state.fileUrl) URL.revokeObjectURL(state.fileUrl);
  state.file = state.fileUrl = null;
  state.photoJob = null;
  $("photo-preview").hidden = true;
  $("drop-text").hidden = false;
  $("photo-name").textContent = "";
  $("change-photo").hidden = true;
  $("generate").disabled = true;
}

function setupPhoto() {
  const drop = $("drop");
  const input = $("photo-input");
  input.addEventListener("change", () => {
    if (input.files && input.files[0]) setPhoto(input.files[0], input.files[0].name);
  });
  for (const type of ["dragenter", "dragover"]) {
    drop.addEventListener(type, (event) => {
      event.preventDefault();
      drop.classList.add("over");
    });
  }
  for (const type of ["dragleave", "drop"]) {
    drop.addEventListener(type, () => drop.classList.remove("over"));
  }
  drop.addEventListener("drop", (event) => {
    event.preventDefault();
    const file = event.dataTransfer && event.dataTransfer.files[0];
    if (file) setPhoto(file, file.name);
  });
  drop.addEventListener("keydown", (event) => {
    if (event.key === "Enter" || event.key === " ") input.click();
  });
  $("change-photo").addEventListener("click", () => input.click());
  $("take-photo").addEventListener("click", takePhoto);
}

async function takePhoto() {
  const button = $("take-photo");
  button.disabled = true;
  button.textContent = "Taking photo…";
  clearError();
  try {
    const response = await api("/api/camera/capture", { method: "POST" });
    const blob = await response.blob();
    setPhoto(blob, blob.type === "image/png" ? "camera.png" : "camera.jpg");
  } catch (err) {
    showError(err.message, "Check that the camera is on and reachable, then try again.");
  } finally {
    button.disabled = false;
    button.textContent = "Take photo";
  }
}

// ---- jobs --------------------------------------------------------------------------------

async function generate() {
  if (!state.file) return;
  clearError();
  const form = new FormData();
  form.append("photo", state.file, state.fileName || "photo");
  form.append("points", $("points").value);
  form.append("variants", $("variants").value);
  if ($("max-size").value) form.append("max_size", $("max-size").value);
  if ($("seed").value) form.append("seed", $("seed").value);
  form.append("segmenter", $("no-segmenter").checked ? "none" : "mediapipe");
  form.append("frame", $("frame").value);
  if ($("person").value) form.append("person", $("person").value);
  $("generate").disabled = true;
  showProgress({ state: "queued", message: "Uploading and checking the photo (queued while the server is busy)", done: 0, total: 1 });
  try {
    const job = await apiJson("/api/jobs", { method: "POST", body: form });
    state.photoJob = job.id; // the photo shown is this job's already
    openJob(job);
  } catch (err) {
    $("progress").hidden = true;
    const hints = { 400: "Try another photo file (JPEG or PNG).", 503: "Try again in a minute." };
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
async function deleteJob() {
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
  if (state.events) {
    state.events.close();
    state.events = null;
  }
  stopAnimation();
  state.job = null;
  state.selected = null;
  state.plan = null;
  for (const id of ["gallery-card", "viewer", "progress", "delete-job"]) $(id).hidden = true;
  clearError();
  clearPhoto(); // its photo is gone from the server: not kept in the page to upload again
  const query = new URLSearchParams(window.location.search);
  query.delete("job");
  const search = query.toString();
  history.replaceState(null, "", window.location.pathname + (search ? `?${search}` : ""));
  loadJobs();
}

async function cancelJob() {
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

function openJob(job) {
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
  if (state.photoJob !== job.id) restorePhoto(job);
  markCurrentJob();
  renderJob();
  if (job.state === "queued" || job.state === "running") follow(job.id);
  else if (job.chosen) select(job.chosen);
}

// A job opened again (a reload, the list, ?job=) shows what it was made with: its settings in
// the form and its photo, so it can be generated again with other settings without uploading.
function offers(select, value) {
  return [...select.options].some((o) => o.value === String(value));
}

function fillForm(params) {
  if (!params) return;
  const set = (id, value) => {
    const field = $(id);
    if (value == null) {
      field.value = "";
      return;
    }
    if (field.tagName === "SELECT" && !offers(field, value)) {
      return; // a value the page does not offer (set through the API): keep the page's
    }
    field.value = String(value);
  };
  set("points", params.points);
  set("variants", params.variants);
  set("max-size", params.max_size);
  set("seed", params.seed);
  set("frame", params.frame);
  set("person", params.person);
  $("no-segmenter").checked = params.segmenter === "none";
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

function renderGallery() {
  const job = state.job;
  const gallery = $("gallery");
  gallery.replaceChildren();
  const best = Math.max(...job.variants.map((v) => v.likeness ?? -1));
  for (const v of job.variants) {
    const card = document.createElement("button");
    card.type = "button";
    card.className = "variant";
    card.dataset.variant = String(v.index);
    card.classList.toggle("selected", v.index === state.selected);
    card.classList.toggle("chosen", v.index === job.chosen);
    const img = document.createElement("img");
    img.src = apiUrl(`/api/jobs/${job.id}/variants/${v.index}/curve.svg`);
    img.alt = `variant ${v.index}`;
    img.loading = "lazy";
    const caption = document.createElement("span");
    caption.className = "caption";
    const likeness = v.likeness == null ? "" : ` · likeness ${v.likeness.toFixed(3)}`;
    caption.textContent = `${v.index}${likeness}`;
    card.append(img, caption);
    // the tags sit under the drawing, not over it (they hid the hair)
    const tags = document.createElement("div");
    tags.className = "tags";
    const addTag = (text, kind) => {
      const tag = document.createElement("span");
      tag.className = `tag ${kind}`;
      tag.textContent = text;
      tags.append(tag);
      return tag;
    };
    if (v.likeness === best && job.variants.length > 1) addTag("most alike", "");
    if (v.index === job.chosen) addTag("✓ chosen", "chosen-tag");
    if (v.scratch) {
      // an edge runs straight over the blank paper: the robot would draw it as a scratch
      const tag = addTag(`scratch: ${Math.round(v.background_px)} px over the paper`, "scratch-tag");
      tag.title =
        `a straight stroke runs ${Math.round(v.background_px)} px ` +
        `(${(100 * v.background_share).toFixed(1)} % of the long side) over the background`;
      card.classList.add("has-scratch");
    }
    if (tags.childElementCount) card.append(tags);
    card.addEventListener("click", () => select(v.index));
    gallery.append(card);
  }
  const p = job.params;
  $("gallery-info").textContent =
    `${job.photo_name}: ${plural(job.variants.length, "curve")} of ${p.points.toLocaleString()} points, ` +
    `seeds ${job.base_seed}…, made in ${job.seconds ?? "?"} s. ` +
    `Each curve is drawn as a ${job.drawing.pen_mm} mm pen draws it on a ` +
    `${job.drawing.size_mm} mm portrait. ` +
    (job.likeness_meaning ? `Likeness: ${job.likeness_meaning}.` : "");
}

function select(index) {
  const job = state.job;
  const variant = job.variants.find((v) => v.index === index);
  if (!variant) return;
  state.selected = index;
  stopAnimation();
  renderGallery();
  $("viewer").hidden = false;
  $("viewer-index").textContent = String(index);
  $("viewer-stats").textContent =
    `seed ${variant.seed} · ${variant.points.toLocaleString()} points · ` +
    `length ${Math.round(variant.length_px).toLocaleString()} px` +
    (variant.likeness == null ? "" : ` · likeness ${variant.likeness.toFixed(3)}`);
  $("viewer-photo").src = apiUrl(`/api/jobs/${job.id}/framed.jpg`);
  $("viewer-curve").src = apiUrl(`/api/jobs/${job.id}/variants/${index}/curve.svg`);
  renderChoice();
  // on a narrow screen the large view is far below the gallery: bring it up
  if ($("viewer").getBoundingClientRect().top > window.innerHeight * 0.7) {
    $("viewer").scrollIntoView({ behavior: "smooth", block: "start" });
  }
}

function renderChoice() {
  const chosen = state.job.chosen === state.selected;
  $("choose").hidden = chosen;
  $("chosen-mark").hidden = !chosen;
  $("drawing").hidden = !chosen;
  if (chosen) loadPlan();
}

async function choose() {
  clearError();
  const button = $("choose");
  button.disabled = true;
  try {
    state.job = await postJson(`/api/jobs/${state.job.id}/choose`, { variant: state.selected });
    renderGallery();
    renderChoice();
    loadJobs();
  } catch (err) {
    showError(err.message);
  } finally {
    button.disabled = false;
  }
}

// ---- the drawing: plan, preview, downloads -----------------------------------------------

async function loadPlan() {
  const job = state.job;
  const index = state.selected;
  const base = `/api/jobs/${job.id}/variants/${index}`;
  updateDownloads();
  $("plan-text").textContent = "Planning the drawing…";
  $("preview-play").disabled = true;
  try {
    const plan = await apiJson(`${base}/plan`);
    if (state.job.id !== job.id || state.selected !== index) return;
    state.plan = plan;
    const [w, h] = plan.size_mm;
    $("plan-text").textContent =
      `${w.toFixed(0)} × ${h.toFixed(0)} mm on the ${plan.sheet_mm[0]} × ${plan.sheet_mm[1]} mm sheet · ` +
      `${plan.path_length_m.toFixed(2)} m of line · planned ${minutes(plan.planned_s)} ` +
      `(stop-and-go would take ${minutes(plan.stop_and_go_s)})`;
    $("plan-warning").hidden = plan.robot_ok;
    $("plan-warning").textContent = plan.robot_ok ? "" : `The robot cannot draw this: ${plan.reach_error}`;
    $("clock").textContent = clock(0);
    // the clock runs over the line as drawn (the preview's time; the pen's lift and travel
    // to the start, in the planned total above, are not animated)
    $("clock-total").textContent = clock(plan.preview.t[plan.preview.t.length - 1]);
    setupCanvas(plan);
    $("preview-play").disabled = false;
    $("send").disabled = !plan.robot_ok;
  } catch (err) {
    $("plan-text").textContent = "";
    showError(err.message);
  }
}

// The downloads are for the chosen device and paper (the robot's plan drives the preview).
function deviceQuery() {
  const device = state.info.devices.find((d) => d.name === $("device").value);
  if (!device || device.kind === "robot") {
    // the robot draws on its configured sheet
    return new URLSearchParams({ device: $("device").value }).toString();
  }
  const params = new URLSearchParams({
    device: device.name,
    paper: $("paper").value,
    orientation: $("orientation").value,
  });
  return params.toString();
}

async function updateDownloads() {
  const job = state.job;
  const index = state.selected;
  if (!job || index == null) return;
  const base = `/api/jobs/${job.id}/variants/${index}`;
  const device = state.info.devices.find((d) => d.name === $("device").value);
  const query = deviceQuery();
  const links = DRAWING_FORMATS.map((fmt) => $(`dl-${fmt}`));
  for (const fmt of DRAWING_FORMATS) {
    const link = $(`dl-${fmt}`);
    const offered = device && device.formats.includes(fmt);
    link.hidden = !offered;
    link.href = apiUrl(`${base}/download/${fmt}?${query}`);
  }
  // no file until the plan says this device can draw it on this paper
  for (const link of links) setLinkEnabled(link, false);
  $("dl-json").href = apiUrl(`${base}/download/json`);
  $("paper").disabled = $("orientation").disabled = device && device.kind === "robot";
  $("device-text").textContent = "";
  try {
    const plan = await apiJson(`${base}/plan?${query}`);
    if (state.job.id !== job.id || state.selected !== index || deviceQuery() !== query) return;
    const [w, h] = plan.size_mm;
    $("device-text").textContent =
      `On the ${plan.device_label}, ${plan.paper}: ${w.toFixed(0)} × ${h.toFixed(0)} mm, ` +
      `planned ${minutes(plan.planned_s)}.`;
    for (const link of links) setLinkEnabled(link, true);
    // the robot's program only where it can reach every point (the plotter files still work)
    setLinkEnabled($("dl-urscript"), plan.robot_ok);
  } catch (err) {
    if (state.job.id !== job.id || state.selected !== index || deviceQuery() !== query) return;
    $("device-text").textContent = `The ${device ? device.label : "device"} cannot draw this: ${err.message}`;
  }
}

const DRAWING_FORMATS = ["svg", "urscript", "gcode", "hpgl"];

function setLinkEnabled(link, enabled) {
  link.classList.toggle("disabled", !enabled);
  link.setAttribute("aria-disabled", String(!enabled));
}

// A file is made when it is asked for, and can still be refused then (an HPGL plotter's
// range is checked only when its file is written): fetch it first, so that a refusal is said
// on the page instead of a download that silently fails.
async function download(event) {
  const link = event.currentTarget;
  event.preventDefault();
  if (link.classList.contains("disabled")) return;
  try {
    const response = await api(link.getAttribute("href"));
    const disposition = response.headers.get("Content-Disposition") || "";
    const name = (disposition.match(/filename="([^"]+)"/) || [])[1] || "chitrakar-drawing";
    const url = URL.createObjectURL(await response.blob());
    const save = document.createElement("a");
    save.href = url;
    save.download = name;
    document.body.append(save);
    save.click();
    save.remove();
    setTimeout(() => URL.revokeObjectURL(url), 60_000);
  } catch (err) {
    $("device-text").textContent = `Could not make the ${link.textContent} file: ${err.message}`;
  }
}

// The preview draws the planned path with the planned timing (slower into sharp corners),
// sped up by the chosen factor: ink on one canvas, the pen on another above it.
function setupCanvas(plan) {
  const path = plan.preview.path_mm;
  let minX = Infinity, minY = Infinity, maxX = -Infinity, maxY = -Infinity;
  for (const [x, y] of path) {
    minX = Math.min(minX, x); maxX = Math.max(maxX, x);
    minY = Math.min(minY, y); maxY = Math.max(maxY, y);
  }
  const stage = $("stage");
  const cssWidth = Math.min(stage.parentElement.clientWidth, 520);
  const pad = 8;
  const scale = (cssWidth - 2 * pad) / Math.max(maxX - minX, 1e-6);
  const cssHeight = Math.ceil((maxY - minY) * scale + 2 * pad);
  const ratio = window.devicePixelRatio || 1;
  const points = path.map(([x, y]) => [(pad + (x - minX) * scale) * ratio, (pad + (maxY - y) * scale) * ratio]);
  for (const canvas of [$("preview-ink"), $("preview-pen")]) {
    canvas.width = Math.round(cssWidth * ratio);
    canvas.height = Math.round(cssHeight * ratio);
    canvas.style.width = `${cssWidth}px`;
    canvas.style.height = `${cssHeight}px`;
  }
  stage.style.height = `${cssHeight}px`;
  // the ink at the pen's width to the preview's scale (at least a device pixel)
  const penMm = (state.job && state.job.drawing && state.job.drawing.pen_mm) || 0.5;
  state.anim = {
    pen: Math.max(1, penMm * scale * ratio),
    points,
    t: plan.preview.t,
    total: plan.preview.t[plan.preview.t.length - 1],
    ratio,
    simTime: 0,
    playing: false,
    drawn: 0,
    last: points[0],
    frame: null,
    wallStart: 0,
    simStart: 0,
  };
  clearCanvas(true);
}

function clearCanvas(ghost) {
  const anim = state.anim;
  const ink = $("preview-ink").getContext("2d");
  ink.clearRect(0, 0, ink.canvas.width, ink.canvas.height);
  if (ghost) {
    // the whole line, faint: where the pen is going
    ink.strokeStyle = "rgba(60, 50, 40, 0.10)";
    ink.lineWidth = anim.ratio;
    ink.beginPath();
    anim.points.forEach(([x, y], i) => (i ? ink.lineTo(x, y) : ink.moveTo(x, y)));
    ink.closePath();
    ink.stroke();
  }
  $("preview-pen").getContext("2d").clearRect(0, 0, ink.canvas.width, ink.canvas.height);
  anim.drawn = 0;
  anim.last = anim.points[0];
  anim.simTime = 0;
}

function indexAt(t, time) {
  let lo = 0, hi = t.length - 1;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (t[mid] <= time) lo = mid; else hi = mid - 1;
  }
  return lo;
}

function drawTo(time) {
  const anim = state.anim;
  const { points, t } = anim;
  const k = indexAt(t, time);
  let tip = points[k];
  if (k < points.length - 1) {
    const f = (time - t[k]) / Math.max(t[k + 1] - t[k], 1e-9);
    tip = [points[k][0] + f * (points[k + 1][0] - points[k][0]), points[k][1] + f * (points[k + 1][1] - points[k][1])];
  }
  const ink = $("preview-ink").getContext("2d");
  ink.strokeStyle = "#1d1a17";
  ink.lineWidth = anim.pen;
  ink.lineJoin = "round";
  ink.lineCap = "round";
  ink.beginPath();
  ink.moveTo(anim.last[0], anim.last[1]);
  for (let i = anim.drawn + 1; i <= k; i++) ink.lineTo(points[i][0], points[i][1]);
  ink.lineTo(tip[0], tip[1]);
  ink.stroke();
  anim.drawn = Math.max(anim.drawn, k);
  anim.last = tip;
  const pen = $("preview-pen").getContext("2d");
  pen.clearRect(0, 0, pen.canvas.width, pen.canvas.height);
  pen.fillStyle = "#c2452d";
  pen.beginPath();
  pen.arc(tip[0], tip[1], 3.5 * anim.ratio, 0, 2 * Math.PI);
  pen.fill();
  $("clock").textContent = clock(time);
}

function speed() {
  return Number($("preview-speed").value) || 10;
}

function tick(now) {
  const anim = state.anim;
  if (!anim || !anim.playing) return;
  const time = Math.min(anim.total, anim.simStart + ((now - anim.wallStart) / 1000) * speed());
  anim.simTime = time;
  drawTo(time);
  if (time >= anim.total) {
    anim.playing = false;
    $("preview-play").textContent = "▶ Preview drawing";
    $("clock").textContent = clock(anim.total);
    return;
  }
  anim.frame = requestAnimationFrame(tick);
}

function playPause() {
  const anim = state.anim;
  if (!anim) return;
  if (anim.playing) {
    anim.playing = false;
    cancelAnimationFrame(anim.frame);
    $("preview-play").textContent = "▶ Resume";
    return;
  }
  if (anim.simTime >= anim.total) clearCanvas(true);
  anim.playing = true;
  anim.wallStart = performance.now();
  anim.simStart = anim.simTime;
  $("preview-play").textContent = "❚❚ Pause";
  $("preview-restart").disabled = false;
  anim.frame = requestAnimationFrame(tick);
}

function restart() {
  const anim = state.anim;
  if (!anim) return;
  const wasPlaying = anim.playing;
  anim.playing = false;
  cancelAnimationFrame(anim.frame);
  clearCanvas(true);
  $("clock").textContent = clock(0);
  $("preview-play").textContent = "▶ Preview drawing";
  if (wasPlaying) playPause();
}

function stopAnimation() {
  if (state.anim) {
    state.anim.playing = false;
    cancelAnimationFrame(state.anim.frame);
  }
  $("preview-play").textContent = "▶ Preview drawing";
}

// ---- the robot ---------------------------------------------------------------------------

function renderRobot(status) {
  const badge = $("robot-badge");
  if (!status.configured) return;
  const words = {
    idle: "ready",
    sending: "drawing",
    stopping: "stopping",
    done: "finished",
    stopped: "stopped",
    error: "error",
  };
  badge.hidden = false;
  badge.textContent = `Robot ${status.host}: ${words[status.state] || status.state}`;
  badge.dataset.state = status.state;
  const box = $("send-status");
  if (status.state === "idle") {
    box.hidden = true;
    return;
  }
  box.hidden = false;
  const active = status.state === "sending" || status.state === "stopping";
  $("stop").hidden = !active;
  $("pause").hidden = status.state !== "sending";
  $("pause").textContent = status.paused ? "▶ Play" : "Pause";
  $("resume").hidden = !(status.state === "stopped" || status.state === "error") || status.job !== (state.job && state.job.id);
  $("send").disabled = active || !(state.plan && state.plan.robot_ok);
  const elapsed = status.elapsed_s || 0;
  const left = status.left_s;
  const share = status.state === "done" ? 1 : left == null ? 0 : elapsed / Math.max(elapsed + left, 1e-9);
  $("send-fill").style.width = `${Math.round(share * 100)}%`;
  const what = `variant ${status.variant} of job ${String(status.job).slice(0, 8)}`;
  let text;
  if (status.state === "sending" && !status.program) {
    text = `Sending ${what} to the robot…`;
  } else if (status.state === "sending") {
    text = `${status.paused ? "Paused" : "Drawing"} ${what}: move ~${(status.move || 0).toLocaleString()} ` +
      `of ${(status.moves || 0).toLocaleString()}, program ${status.program} of ${status.programs}, ` +
      `${clock(elapsed)} elapsed` + (left == null ? "" : `, about ${clock(left)} left`);
  } else if (status.state === "stopping") {
    text = "Stopping the robot…";
  } else if (status.state === "done") {
    text = `Finished ${what}: ${status.completed} of ${status.programs} programs in ${clock(elapsed)}.`;
  } else if (status.state === "stopped") {
    text = `Stopped after ${clock(elapsed)}, pen lifted (${status.completed} of ${status.programs} ` +
      `programs completed, up to vertex ${(status.move || 0).toLocaleString()}).`;
  } else {
    text = `The robot reported a problem: ${status.error}`;
  }
  $("send-text").textContent = text;
  box.classList.toggle("failed", status.state === "error");
}

async function pollRobot() {
  clearTimeout(state.robotTimer);
  try {
    const status = await apiJson("/api/robot");
    renderRobot(status);
    if (status.state === "sending" || status.state === "stopping") {
      state.robotTimer = setTimeout(pollRobot, 500);
    }
  } catch (err) {
    state.robotTimer = setTimeout(pollRobot, 2000);
  }
}

function askSend() {
  const plan = state.plan;
  if (!plan) return;
  const [w, h] = plan.size_mm;
  $("confirm-text").textContent =
    `Variant ${state.selected}, ${w.toFixed(0)} × ${h.toFixed(0)} mm, planned ${minutes(plan.planned_s)} ` +
    `(${plan.programs} program${plan.programs === 1 ? "" : "s"}), on the robot at ${state.info.robot.host}.`;
  $("confirm-send").showModal();
}

async function send() {
  clearError();
  try {
    const status = await postJson("/api/robot/send", { job: state.job.id, confirm: true });
    renderRobot(status);
    pollRobot();
  } catch (err) {
    showError(err.message);
  }
}

async function pauseRobot() {
  try {
    const status = await apiJson("/api/robot");
    renderRobot(await postJson(status.paused ? "/api/robot/play" : "/api/robot/pause", {}));
    pollRobot();
  } catch (err) {
    showError(err.message);
  }
}

async function resumeRobot() {
  clearError();
  try {
    renderRobot(await postJson("/api/robot/send", { job: state.job.id, confirm: true, resume: true }));
    pollRobot();
  } catch (err) {
    showError(err.message);
  }
}

async function stopRobot() {
  try {
    renderRobot(await postJson("/api/robot/stop", {}));
    pollRobot();
  } catch (err) {
    showError(`${err.message}. Use the robot's emergency stop if it is still moving.`);
  }
}

// ---- earlier jobs ------------------------------------------------------------------------

function markCurrentJob() {
  for (const item of document.querySelectorAll("#jobs .job")) {
    item.classList.toggle("current", state.job !== null && item.dataset.job === state.job.id);
  }
}

async function loadJobs() {
  let jobs;
  try {
    jobs = (await apiJson("/api/jobs")).jobs;
  } catch (err) {
    return;
  }
  const list = $("jobs");
  list.replaceChildren();
  $("history").hidden = jobs.length === 0;
  for (const job of jobs) {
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
    const when = new Date(job.created).toLocaleString();
    const status = job.state === "done"
      ? (job.chosen ? `variant ${job.chosen} chosen` : plural(job.variants.length, "variant"))
      : job.state === "error" ? (job.error_type === "cancelled" ? "cancelled" : "failed") : "in progress";
    text.textContent = `${job.photo_name} · ${when} · ${status}`;
    item.append(text);
    item.addEventListener("click", async () => {
      try {
        openJob(await apiJson(`/api/jobs/${job.id}`));
        window.scrollTo({ top: 0, behavior: "smooth" });
      } catch (err) {
        showError(err.message);
      }
    });
    list.append(item);
  }
  markCurrentJob();
}

// ---- start -------------------------------------------------------------------------------

async function start() {
  state.token = readToken();
  // another tab (or person) may have chosen meanwhile: the choice shown is the server's
  document.addEventListener("visibilitychange", async () => {
    const job = state.job;
    if (document.visibilityState !== "visible" || !job || job.state !== "done") return;
    try {
      const fresh = await apiJson(`/api/jobs/${job.id}`);
      if (!state.job || state.job.id !== fresh.id || fresh.chosen === job.chosen) return;
      state.job = fresh;
      renderGallery();
      if (state.selected != null) renderChoice();
      loadJobs();
    } catch (err) {
      // deleted meanwhile, or the server is gone: the next action says so
    }
  });
  // the printed address pasted into this tab changes only its #token=...: take it then
  window.addEventListener("hashchange", () => {
    if (new URLSearchParams(window.location.hash.slice(1)).get("token")) window.location.reload();
  });
  $("token-form").addEventListener("submit", (event) => {
    event.preventDefault();
    sessionStorage.setItem("chitrakar-token", $("token-input").value.trim());
    window.location.reload();
  });
  let info;
  try {
    info = await apiJson("/api/info");
  } catch (err) {
    if (err.status !== 401) showError(err.message);
    return;
  }
  state.info = info;
  fillSelect($("points"), info.choices.points, info.defaults.points, (n) => n.toLocaleString());
  fillSelect($("variants"), info.choices.variants, info.defaults.variants, String);
  setupForm(info.fields);
  $("max-mb").textContent = String(Math.round(info.limits.upload_bytes / 2 ** 20));
  $("take-photo").hidden = !info.camera;
  if (info.camera) $("take-photo").title = `from ${info.camera}`;
  $("robot-panel").hidden = !info.robot.configured;
  setupPhoto();
  $("generate").addEventListener("click", generate);
  $("cancel-job").addEventListener("click", cancelJob);
  $("delete-job").addEventListener("click", deleteJob);
  $("choose").addEventListener("click", choose);
  $("preview-play").addEventListener("click", playPause);
  $("preview-restart").addEventListener("click", restart);
  $("preview-speed").addEventListener("change", () => {
    const anim = state.anim;
    if (anim && anim.playing) {
      anim.wallStart = performance.now();
      anim.simStart = anim.simTime;
    }
  });
  $("send").addEventListener("click", askSend);
  $("confirm-send").addEventListener("close", () => {
    if ($("confirm-send").returnValue === "draw") send();
  });
  $("stop").addEventListener("click", stopRobot);
  $("pause").addEventListener("click", pauseRobot);
  $("resume").addEventListener("click", resumeRobot);
  fillSelect($("device"), info.devices.map((d) => d.name), info.device,
    (n) => info.devices.find((d) => d.name === n).label);
  fillSelect($("paper"), info.papers, "a4", (p) => p.toUpperCase());
  for (const id of ["device", "paper", "orientation"]) {
    // the machine and paper are the person's, not the job's: kept across reloads
    const saved = localStorage.getItem(`chitrakar-${id}`);
    if (saved && offers($(id), saved)) $(id).value = saved;
    $(id).addEventListener("change", () => {
      localStorage.setItem(`chitrakar-${id}`, $(id).value);
      updateDownloads();
    });
  }
  for (const fmt of [...DRAWING_FORMATS, "json"]) {
    $(`dl-${fmt}`).addEventListener("click", download);
  }
  if (info.robot.configured) pollRobot();
  await loadJobs();
  const wanted = new URLSearchParams(window.location.search).get("job");
  if (wanted) {
    try {
      openJob(await apiJson(`/api/jobs/${encodeURIComponent(wanted)}`));
    } catch (err) {
      showError(err.message);
    }
  }
}

start();
