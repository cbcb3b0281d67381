// Chitrakar Studio's page: photo -> job with live progress -> gallery -> choice -> preview,
// downloads and the robot. Plain JavaScript in ES modules, no build step; the API is /api/*
// (see chitrakar/web/routes). This module, the page's entry, wires it up.

import { $, state } from "./state.js";
import { apiJson, readToken } from "./api.js";
import { fillSelect, showError } from "./words.js";
import { offers, setupForm } from "./form.js";
import { setupPhoto } from "./photo.js";
import { cancelJob, deleteJob, generate, openJob, setupJobs } from "./jobs.js";
import { choose, renderChoice, renderGallery } from "./gallery.js";
import { download, DRAWING_FORMATS, setupChanged } from "./drawing.js";
import { playPause, restart } from "./preview.js";
import {
  askNewSheet, askResume, askSend, confirmed, leaveQueue, listenRobot, pauseRobot, queueJob,
  sheetReady, stopRobot,
} from "./robot.js";
import { loadJobs, setupHistory } from "./history.js";
import { offerTimelapse } from "./timelapse.js";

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
  $("robot-panel").hidden = !(info.robot.configured || info.plotter.configured);
  setupPhoto();
  $("generate").addEventListener("click", generate);
  $("cancel-job").addEventListener("click", cancelJob);
  $("delete-job").addEventListener("click", deleteJob);
  // the next sitter, the job's name, the list (paged; hidden in sitter view)
  setupJobs();
  setupHistory();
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
    if ($("confirm-send").returnValue === "draw") confirmed();
  });
  $("stop").addEventListener("click", stopRobot);
  $("stop-drawing").addEventListener("click", stopRobot);
  $("pause").addEventListener("click", pauseRobot);
  $("resume").addEventListener("click", askResume);
  $("new-sheet").addEventListener("click", askNewSheet);
  $("queue-job").addEventListener("click", queueJob);
  $("leave-queue").addEventListener("click", leaveQueue);
  $("sheet-ready").addEventListener("click", sheetReady);
  // the device shown first is one this Studio draws on: the plotter when it has no robot
  const first = info.plotter.configured && !info.robot.configured ? info.plotter.device : info.device;
  fillSelect($("device"), info.devices.map((d) => d.name), first,
    (n) => info.devices.find((d) => d.name === n).label);
  fillSelect($("paper"), info.papers, "a4", (p) => p.toUpperCase());
  for (const id of ["device", "paper", "orientation"]) {
    // the machine and paper are the person's, not the job's: kept across reloads
    const saved = localStorage.getItem(`chitrakar-${id}`);
    if (saved && offers($(id), saved)) $(id).value = saved;
    $(id).addEventListener("change", () => {
      localStorage.setItem(`chitrakar-${id}`, $(id).value);
      setupChanged();
    });
  }
  for (const id of ["draw-size", "draw-margin", "draw-fit"]) {
    $(id).addEventListener("change", setupChanged); // the size on paper: a new plan
  }
  for (const fmt of [...DRAWING_FORMATS, "json"]) {
    $(`dl-${fmt}`).addEventListener("click", download);
  }
  offerTimelapse(); // "Download time-lapse" (timelapse.js)
  // the drawing device's status is pushed (every tab shows the same); drawn on the job once open
  if (info.robot.configured || info.plotter.configured) listenRobot();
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
