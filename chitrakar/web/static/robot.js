// The robot: its state, and the chosen variant sent to it, paused, played, resumed and stopped.

import { $, state } from "./state.js";
import { apiJson, postJson } from "./api.js";
import { clearError, clock, minutes, showError } from "./words.js";
import { renderChoice, renderGallery } from "./gallery.js";
import { plotterText, sendTarget, updateSend } from "./drawing.js";

function renderRobot(status) {
  const badge = $("robot-badge");
  state.status = status;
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
  const device = status.kind === "plotter" ? `Plotter ${status.port}` : `Robot ${status.host}`;
  badge.textContent = `${device}: ${words[status.state] || status.state}`;
  badge.dataset.state = status.state;
  const box = $("send-status");
  if (status.state === "idle") {
    box.hidden = true;
    updateSend();
    return;
  }
  box.hidden = false;
  const active = status.state === "sending" || status.state === "stopping";
  $("stop").hidden = !active;
  $("pause").hidden = status.state !== "sending";
  $("pause").textContent = status.paused ? "▶ Play" : "Pause";
  $("resume").hidden = !(status.state === "stopped" || status.state === "error") ||
    status.job !== (state.job && state.job.id) || status.resumable === false;
  updateSend();
  const elapsed = status.elapsed_s || 0;
  const left = status.left_s;
  const share = status.state === "done" ? 1 : left == null ? 0 : elapsed / Math.max(elapsed + left, 1e-9);
  $("send-fill").style.width = `${Math.round(share * 100)}%`;
  const what = `variant ${status.variant} of job ${String(status.job).slice(0, 8)}`;
  let text;
  if (status.kind === "plotter") {
    text = plotterText(status, what);
  } else if (status.state === "sending" && !status.program) {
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

export async function pollRobot() {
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

export function askSend() {
  const target = sendTarget();
  if (!target) return;
  const plan = target.plan;
  // what the confirmation names is what is sent: this variant, planned as shown for the device
  // shown (another tab may choose another meanwhile: the server then refuses, 409)
  state.confirming = { job: state.job.id, variant: state.selected, plan: plan.digest, ...target.setup };
  const [w, h] = plan.size_mm;
  const programs = target.kind === "robot"
    ? ` (${plan.programs} program${plan.programs === 1 ? "" : "s"})` : "";
  $("confirm-title").textContent = `Draw it on the ${target.kind}?`;
  $("confirm-text").textContent =
    `Variant ${state.selected}, ${w.toFixed(0)} × ${h.toFixed(0)} mm, planned ${minutes(plan.planned_s)}` +
    `${programs}, on ${target.where}.`;
  $("confirm-send").showModal();
}

export async function send() {
  const asked = state.confirming;
  state.confirming = null;
  if (asked) await sendVariant({ ...asked, confirm: true });
}

async function sendVariant(request) {
  clearError();
  try {
    renderRobot(await postJson("/api/robot/send", request));
    pollRobot();
  } catch (err) {
    showError(err.message);
    if (err.status === 409 && state.job && state.job.id === request.job) refreshJob();
  }
}

// Another tab chose another variant (or the plan changed): show the job as it is now.
async function refreshJob() {
  try {
    const job = await apiJson(`/api/jobs/${state.job.id}`);
    if (!state.job || state.job.id !== job.id) return;
    state.job = job;
    renderGallery();
    renderChoice();
  } catch (err) {
    // the error shown already says what to do
  }
}

export async function pauseRobot() {
  try {
    const status = await apiJson("/api/robot");
    renderRobot(await postJson(status.paused ? "/api/robot/play" : "/api/robot/pause", {}));
    pollRobot();
  } catch (err) {
    showError(err.message);
  }
}

export async function resumeRobot() {
  if (!state.job || !state.plan) return;
  const plan = state.plan.digest;
  await sendVariant({ job: state.job.id, variant: state.selected, plan, confirm: true, resume: true });
}

export async function stopRobot() {
  try {
    renderRobot(await postJson("/api/robot/stop", {}));
    pollRobot();
  } catch (err) {
    showError(`${err.message}. Use the robot's emergency stop if it is still moving.`);
  }
}
