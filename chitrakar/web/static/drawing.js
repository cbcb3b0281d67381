// The chosen variant's drawing: its plan on the robot, and its files for the chosen device
// and paper.

import { $, state } from "./state.js";
import { api, apiJson, apiUrl } from "./api.js";
import { clock, minutes, showError } from "./words.js";
import { setupCanvas } from "./preview.js";
import { renderRobotPanel } from "./robot.js";

export async function loadPlan() {
  const job = state.job;
  const index = state.selected;
  const base = `/api/jobs/${job.id}/variants/${index}`;
  updateDownloads();
  state.plan = null; // another variant's plan must not be the one a confirmation names
  $("send").disabled = true;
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
    renderRobotPanel(); // what the robot can do with it now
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

export async function updateDownloads() {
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

export const DRAWING_FORMATS = ["svg", "urscript", "gcode", "hpgl"];

function setLinkEnabled(link, enabled) {
  link.classList.toggle("disabled", !enabled);
  link.setAttribute("aria-disabled", String(!enabled));
}

// A file is made when it is asked for, and can still be refused then (an HPGL plotter's
// range is checked only when its file is written): fetch it first, so that a refusal is said
// on the page instead of a download that silently fails.
export async function download(event) {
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
