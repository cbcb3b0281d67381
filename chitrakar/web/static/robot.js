// The drawing device (the robot, or the Studio's plotter): its status, pushed to every page
// (/api/robot/events), so that every tab shows the same; the chosen variant sent to it, queued,
// paused, played, resumed or drawn again on a new sheet; and the booth's queue, whose next
// portrait waits for the operator's "Sheet ready". Send draws on the device shown, never one
// device's plan on another.

import { $, state } from "./state.js";
import { apiJson, apiUrl, postJson } from "./api.js";
import { clearError, clock, minutes, showError } from "./words.js";
import { renderChoice, renderGallery } from "./gallery.js";
import { openJob } from "./jobs.js";
import { loadJobs } from "./history.js";
import {
  chosenDevice, kindOf, notSentWords, planPending, plotterChosen, plotterText, sendNote, sendTarget,
  sendTargetNow,
} from "./drawing.js";

const ACTIVE = new Set(["sending", "stopping"]);

// what the page shows of the robot, from the latest status the server pushed
export function listenRobot() {
  const events = new EventSource(apiUrl("/api/robot/events"));
  state.robotEvents = events;
  events.addEventListener("robot", (event) => {
    state.robot = state.status = JSON.parse(event.data);
    renderRobot();
  });
  events.onerror = () => {
    const badge = $("robot-badge");
    badge.hidden = false;
    badge.textContent = "Reconnecting to the Studio…";
    badge.dataset.state = "unreachable";
    // EventSource tries again by itself, unless the server refused the stream
    if (events.readyState === EventSource.CLOSED && state.robotEvents === events) {
      setTimeout(listenRobot, 2000);
    }
  };
  new MutationObserver(markJobs).observe($("jobs"), { childList: true });
}

function renderRobot() {
  const status = state.robot;
  if (!status || !status.configured) return;
  renderBadge(status);
  renderRobotPanel();
  renderBooth(status);
  markJobs();
  // a drawing under way can be stopped from every page: here beside the badge, where the
  // page shows no Stop of its own (another portrait, none, or the panel of another device)
  const ownStop = $("stop").offsetParent !== null;
  $("stop-drawing").hidden = status.state !== "sending" || ownStop;
}

// Whether the Studio's plotter draws now (the pages then follow it).
function plotterDrawing() {
  return Boolean(state.status) && state.status.kind === "plotter" && ACTIVE.has(state.status.state);
}

// The robot's own status: the one the pages follow, or, while they follow the plotter, the
// robot's that goes with it (its queue, its sheet, whether it takes a drawing); null: none.
function robotOf(status) {
  if (!status) return null;
  return status.kind === "plotter" ? status.robot || null : status;
}

function name(job) {
  const names = { ...((robotOf(state.robot) || {}).names || {}), ...((state.robot && state.robot.names) || {}) };
  return names[job] || String(job).slice(0, 8);
}

function renderBadge(status) {
  const badge = $("robot-badge");
  let words = { sending: status.paused ? "paused" : "drawing", stopping: "stopping" }[status.state];
  let shown = status.state;
  if (!words) {
    // not drawing: what the latest probe found (never "ready" when nothing answers)
    if (status.reachable === false) {
      words = shown = "unreachable";
    } else if (status.reachable == null && status.kind !== "plotter") {
      words = "checking…";
      shown = "checking";
    } else if (status.hold) {
      // it takes nothing now (a protective stop, a program running): never "ready"
      words = status.hold.what;
      shown = "hold";
    } else {
      words = status.next ? "waiting for a new sheet" : "ready";
      shown = "idle";
    }
  }
  badge.hidden = false;
  const device = status.kind === "plotter" ? `Plotter ${status.port}` : `Robot ${status.host}`;
  badge.textContent = `${device}: ${words}`;
  badge.title = status.reachable === false ? status.probe_error || "" : "";
  badge.dataset.state = shown;
}

function unfinishedOf(status, job, variant) {
  return ((status && status.unfinished) || []).find((u) => u.job === job && u.variant === variant);
}

function vertexWords(vertex, vertices) {
  const share = vertices ? ` (${Math.round((100 * vertex) / vertices)} %)` : "";
  return `vertex ${vertex.toLocaleString()} of ${vertices.toLocaleString()}${share}`;
}

const FAILED = {
  unreachable: (s) => `The robot at ${s.host} never connected, so nothing was drawn: ${s.error}`,
  refused: (s) => `The robot was reached but did not take the drawing (nothing was drawn): ${s.error}`,
  robot: (s) => `The robot reported a problem during the drawing: ${s.error}`,
  studio: (s) => `The Studio failed (not the robot): ${s.error}`,
};

function failedWords(status) {
  return (FAILED[status.error_kind] || FAILED.robot)(status);
}

// where an unfinished drawing stopped, what is left of it, and what can be done
function stoppedWords(found, status, mine) {
  if (!found.vertices) return `Its session state is damaged (${found.problem}): start again on a new sheet.`;
  const after = mine && status.state === "stopped" ? `Stopped after ${clock(status.elapsed_s || 0)}, pen lifted, at` : "Stopped at";
  const left = found.left_s != null ? `; about ${minutes(found.left_s)} left to draw` : "";
  let text = `${after} ${vertexWords(found.vertex, found.vertices)}${left}.`;
  if (found.status === "failed" && found.message && !(mine && status.state === "error")) text += ` It ended with: ${found.message}`;
  if (found.status === "running" || found.status === "paused") text += " The server stopped while it drew.";
  if (found.problem) text += ` It cannot be resumed: ${found.problem}. Start it again on a new sheet.`;
  else if (!found.vertex) text += " Nothing of it was acknowledged as drawn, but the pen may have touched the sheet: resume it from where the arm stands, or start again on a new sheet.";
  return text;
}

function progressWords(status, what) {
  const elapsed = status.elapsed_s || 0;
  const left = status.left_s;
  if (status.state === "stopping") return "Stopping the robot…";
  if (!status.program) {
    const from = status.resumed ? ` (resuming at vertex ${(status.move || 0).toLocaleString()})` : "";
    return `Sending ${what} to the robot${from}…`;
  }
  const paused = status.paused_by === "robot" ? "Paused on the robot" : "Paused";
  return `${status.paused ? paused : "Drawing"} ${what}: move ~${(status.move || 0).toLocaleString()} ` +
    `of ${(status.moves || 0).toLocaleString()}, program ${status.program} of ${status.programs}, ` +
    `${clock(elapsed)} elapsed` + (left == null ? "" : `, about ${clock(left)} left`) +
    (status.paused ? " (the time left holds while paused)" : "");
}

// The robot's part of the open job's drawing: its progress or where it stopped, and what can
// be done with it (called at each status, and once the job's plan is loaded).
export function renderRobotPanel() {
  const job = state.job;
  if (!state.info || !job || state.selected == null) return;
  sendNote();
  const device = chosenDevice();
  if (device && device.kind !== "robot") {
    renderPlotterPanel(state.status);
    return;
  }
  // the robot's book (its queue, its sheet) is in its own status: none while the pages follow
  // the plotter
  const status = robotOf(state.robot) || { configured: state.info.robot.configured };
  if (!status.configured) {
    // no robot here: nothing to send to it (the note under Send says what this Studio draws on)
    $("send").hidden = false;
    $("send").textContent = "Send to robot";
    $("send").disabled = true;
    for (const id of ["queue-job", "queued", "resume", "new-sheet", "send-status"]) $(id).hidden = true;
    return;
  }
  const variant = state.selected;
  const active = ACTIVE.has(status.state);
  const mine = status.job === job.id && status.variant === variant;
  const found = unfinishedOf(status, job.id, variant);
  const queue = status.queue || [];
  const queued = queue.find((q) => q.job === job.id);
  const drawn = (status.drawn || {})[job.id];
  // the drawing panel's plan, the robot's (a plotter's plan is never sent to it)
  const robotOk = Boolean(state.plan && state.plan.robot_ok && kindOf(state.plan.device) === "robot");
  const what = `variant ${variant} of job ${job.id.slice(0, 8)}`;

  let text = null;
  let share = 0;
  if (mine && active) {
    text = progressWords(status, what);
    share = status.moves ? (status.move || 0) / status.moves : 0;
  } else if (found) {
    text = (mine && status.state === "error" ? `${failedWords(status)} ` : "") + stoppedWords(found, status, mine);
    share = found.vertices ? found.vertex / found.vertices : 0;
  } else if (mine && status.state === "done") {
    text = `Finished ${what}: ${status.completed} of ${status.programs} programs in ${clock(status.elapsed_s || 0)}.`;
    share = 1;
  } else if (mine && status.state === "error") {
    text = failedWords(status);
  } else if (mine && status.state === "stopped") {
    text = "Stopped before the robot took any of it: nothing was drawn.";
  } else if (drawn) {
    text = `Drawn (variant ${drawn.variant}).`;
    share = 1;
  }
  // a resume of this drawing: where the arm was found, or why it went on from the vertex
  // acknowledged (the status's resume_note), as long as its status is shown
  if (text != null && mine && status.resumed && status.resume_note) {
    text += ` (resumed: ${status.resume_note})`;
  }
  // the robot takes nothing now, or the plotter draws (one drawing at a time): said, and
  // nothing the server would refuse is offered
  const why = status.hold && !active ? status.hold.why : plotterDrawing() ? "The plotter is drawing: one drawing at a time." : null;
  const held = why != null;
  if (held) text = text == null ? why : `${text} ${why}`;
  const box = $("send-status");
  box.hidden = text == null;
  box.classList.toggle("failed", mine && status.state === "error");
  $("send-text").textContent = text || "";
  $("send-fill").style.width = `${Math.round(Math.min(1, share) * 100)}%`;
  $("pause").hidden = !(mine && status.state === "sending");
  $("pause").textContent = status.paused ? "▶ Play" : "Pause";
  $("stop").hidden = !(mine && active);
  $("resume").hidden = !(found && found.resumable) || (mine && active);
  $("new-sheet").hidden = !found || (mine && active);
  $("resume").disabled = $("new-sheet").disabled = active || held || !robotOk;

  // a half-drawn variant is resumed or started again on a new sheet, never just sent again;
  // while others wait in the queue, this one is queued after them
  const others = queue.length > 0 && !queued;
  $("send").hidden = Boolean(found) || Boolean(queued) || others;
  $("send").disabled = active || held || !robotOk;
  $("send").textContent = drawn ? "Draw again on a new sheet…" : "Send to robot";
  $("queue-job").hidden = Boolean(queued) || (mine && active);
  $("queue-job").disabled = !robotOk;
  $("queued").hidden = !queued && !others;
  $("leave-queue").hidden = !queued;
  if (queued) {
    $("queued-text").textContent = `Waiting in the drawing queue: number ${queued.position} of ${queue.length}` +
      (queued.position === 1 && !active ? ". It is next: put in a new sheet, then press “Sheet ready”." : ".");
  } else if (others) {
    $("queued-text").textContent = `${queue.length} portrait${queue.length === 1 ? " waits" : "s wait"} ` +
      "in the drawing queue: queue this one to draw it after them.";
  }
}

// The Studio's plotter: Send to it (no queue), its progress when it draws this variant, and
// a drawing of it left unfinished on the plotter: Resume or New sheet, never just sent again
// (its book is in the plotter's own status).
function renderPlotterPanel(status) {
  const target = sendTarget();
  const busy = Boolean(status) && ACTIVE.has(status.state);
  const found = plotterUnfinished(status);
  // a plan being made for the values shown (a size typed, then Send clicked: leaving the
  // field remakes it) keeps Send clickable: the click waits for that plan, never lost
  const ok = (Boolean(target) && target.kind === "plotter") || (planPending() && plotterChosen());
  $("send").hidden = Boolean(found);
  $("send").textContent = plotterDrawn(status) ? "Draw again on a new sheet…" : "Send to plotter";
  $("send").disabled = busy || !ok;
  for (const id of ["queue-job", "queued"]) $(id).hidden = true;
  $("resume").hidden = !(found && found.resumable) || busy;
  $("new-sheet").hidden = !found || busy;
  $("new-sheet").disabled = busy || !ok;
  // a resume goes on with the set-up it was drawn with (kept with it), whatever is chosen now
  $("resume").disabled = busy || !(ok || (found && found.plan));
  const mine = Boolean(status) && status.kind === "plotter" && status.job === state.job.id &&
    status.variant === state.selected;
  const box = $("send-status");
  box.hidden = !(mine || found) || (mine && status.state === "idle");
  if (!mine && found) {
    box.classList.remove("failed");
    $("send-text").textContent = `Stopped on the plotter at ${lineWords(found.vertex, found.vertices)}` +
      (found.setup ? ` (${setupWords(found.setup)})` : "") +
      (found.resumable ? ": resume it, or start again on a new sheet."
        : found.problem ? `. It cannot be resumed: ${found.problem}. Start again on a new sheet.`
          : ": start again on a new sheet.");
    $("send-fill").style.width = `${Math.round(found.vertices ? (100 * found.vertex) / found.vertices : 0)}%`;
    $("pause").hidden = $("stop").hidden = true;
    return;
  }
  if (!mine) return;
  const what = `variant ${state.selected} of job ${state.job.id.slice(0, 8)}`;
  box.classList.toggle("failed", status.state === "error");
  $("send-text").textContent = plotterText(status, what);
  const share = status.state === "done" ? 1 : status.lines ? (status.line || 0) / status.lines : 0;
  $("send-fill").style.width = `${Math.round(Math.min(1, share) * 100)}%`;
  $("pause").hidden = status.state !== "sending";
  $("pause").textContent = status.paused ? "▶ Play" : "Pause";
  $("stop").hidden = !busy;
}

// The plotter's own status: the one the pages follow, or, while they follow the robot, the
// plotter's that goes with it (its unfinished drawings, its sheet); null: none.
function plotterOf(status) {
  if (!status) return null;
  return status.kind === "plotter" ? status : status.plotter || null;
}

// The plotter's unfinished drawing of the variant shown (its status carries its book), if any.
function plotterUnfinished(followed) {
  const status = plotterOf(followed);
  if (!status || !state.job) return null;
  return unfinishedOf(status, state.job.id, state.selected) || null;
}

function plotterDrawn(followed) {
  const status = plotterOf(followed);
  return Boolean(status && state.job && (status.drawn || {})[state.job.id]);
}

// A plotter's set-up (the query of its plan) in words: "a3 landscape, 40 mm".
function setupWords(setup) {
  const paper = [setup.paper, setup.orientation].filter(Boolean).join(" ") || "its paper";
  const size = setup.fit ? ", fit to the paper" : setup.size ? `, ${setup.size.replace(/mm$/, " mm")}` : "";
  return `${paper}${size}`;
}

function lineWords(line, lines) {
  const share = lines ? ` (${Math.round((100 * line) / lines)} %)` : "";
  return `line ${line.toLocaleString()} of ${lines.toLocaleString()}${share}`;
}

// "At the robot": the next portrait waiting for a new sheet, the queue, the unfinished drawings
function renderBooth(followed) {
  const status = robotOf(followed); // the robot's booth: its book is in its own status
  if (!status) return;
  const queue = status.queue || [];
  const unfinished = status.unfinished || [];
  $("booth").hidden = !queue.length && !unfinished.length;
  $("booth-next").hidden = !status.next;
  if (status.next) {
    $("booth-next-text").textContent = status.hold
      ? `Next: ${name(status.next.job)} (variant ${status.next.variant}), once the robot is ready. ${status.hold.why}`
      : `Next: ${name(status.next.job)} (variant ${status.next.variant}). Take the last sheet out, ` +
        "put in a new one, then:";
  }
  $("sheet-ready").disabled = Boolean(status.hold) || plotterDrawing();
  $("booth-queue").replaceChildren(...queue.map((q) => boothItem(
    q.job, `${q.position}. ${name(q.job)}, variant ${q.variant}`, "waiting")));
  $("booth-unfinished").replaceChildren(...unfinished.map((u) => boothItem(
    u.job, `Stopped: ${name(u.job)}, variant ${u.variant}` +
      (u.vertices ? ` at ${vertexWords(u.vertex, u.vertices)}` : ""), "stopped")));
}

function boothItem(job, words, kind) {
  const item = document.createElement("li");
  item.dataset.job = job;
  item.dataset.state = kind;
  const text = document.createElement("span");
  text.textContent = words;
  const open = document.createElement("button");
  open.type = "button";
  open.className = "link";
  open.textContent = "Open";
  open.addEventListener("click", async () => {
    try {
      openJob(await apiJson(`/api/jobs/${job}`));
    } catch (err) {
      showError(err.message);
    }
  });
  item.append(text, " ", open);
  return item;
}

// A portrait queued from another tab or device is named under "At the robot": the list takes
// it too (asked for once per job: one on an older page of the list is not fetched again).
const listedFor = new Set();

function listQueuedElsewhere(jobs) {
  const shown = new Set([...document.querySelectorAll("#jobs .job")].map((item) => item.dataset.job));
  const fresh = Object.entries(jobs).filter(([job, found]) =>
    (found.state === "waiting" || found.state === "drawing") && !shown.has(job) && !listedFor.has(job));
  if (!fresh.length) return;
  for (const [job] of fresh) listedFor.add(job);
  loadJobs();
}

// the job list says, of each job, where it is at the robot
function markJobs() {
  const jobs = (state.robot && state.robot.jobs) || {};
  listQueuedElsewhere(jobs);
  for (const item of document.querySelectorAll("#jobs .job")) {
    const found = jobs[item.dataset.job];
    let tag = item.querySelector(".robot-tag");
    if (!found) {
      if (tag) tag.remove();
      continue;
    }
    if (!tag) {
      tag = document.createElement("span");
      tag.className = "robot-tag";
      (item.querySelector(".job-text") || item).append(tag);
    }
    const words = {
      waiting: `waiting, number ${found.position}`,
      drawing: "drawing now",
      drawn: "drawn",
      stopped: state.robot.kind === "plotter"
        ? `stopped on the plotter at ${lineWords(found.vertex || 0, found.vertices || 0)}`
        : `stopped at ${vertexWords(found.vertex || 0, found.vertices || 0)}`,
    };
    tag.textContent = words[found.state] || found.state;
    tag.dataset.state = found.state;
  }
}

function sheetWords(sheet) {
  const whose = sheet.job ? `${name(sheet.job)}'s drawing` : "a deleted job's drawing";
  const found = sheet.job && unfinishedOf(robotOf(state.robot), sheet.job, sheet.variant);
  const how = sheet.state === "drawn" ? "finished"
    : found && found.vertices ? `stopped at ${vertexWords(found.vertex, found.vertices)}` : "unfinished";
  return `The sheet on the robot has ${whose} on it (${how}).`;
}

// the sheet a confirmation is about, by its number (0: a fresh one): the server refuses a new
// sheet's word for it once another drawing has begun on the device (another tab's)
function sheetNumber(status) {
  return status && status.sheet ? status.sheet.n || 0 : 0;
}

// the plotter's (its own status, or the one that goes with the robot's the pages follow)
function plotterSheet() {
  return sheetNumber(plotterOf(state.status));
}

function showConfirm({ title, text, warning, button, action }) {
  state.confirming = action;
  $("confirm-title").textContent = title;
  $("confirm-text").textContent = text;
  $("confirm-warning").hidden = !warning;
  $("confirm-warning").textContent = warning || "";
  $("confirm-draw").textContent = button;
  $("confirm-send").showModal();
}

function shown() {
  // what a confirmation names is what is sent: this variant, planned as shown (another tab
  // may choose another meanwhile: the server then refuses, 409)
  return { job: state.job.id, variant: state.selected, plan: state.plan.digest };
}

function planWords() {
  const plan = state.plan;
  const [w, h] = plan.size_mm;
  return `Variant ${state.selected}, ${w.toFixed(0)} × ${h.toFixed(0)} mm, planned ${minutes(plan.planned_s)} ` +
    `(${plan.programs} program${plan.programs === 1 ? "" : "s"}), on the robot at ${state.info.robot.host}.`;
}

// The device chosen draws its plan for the set-up shown (not the robot's on its sheet).
function plotterShown() {
  const device = chosenDevice();
  return Boolean(device) && device.kind !== "robot";
}

export async function askSend() {
  if (plotterShown()) {
    // the plan of the values shown, made first if they just changed (the click is not lost)
    const target = await sendTargetNow();
    if (!target || target.kind !== "plotter") {
      showError(notSentWords());
      return;
    }
    const status = plotterOf(state.status) || {};
    const request = plotterRequest(target);
    const drawn = (status.drawn || {})[state.job.id];
    const warnings = [];
    if (drawn) warnings.push(`This portrait was drawn already (variant ${drawn.variant}): draw it again on a new sheet?`);
    if (status.sheet) warnings.push("The plotter's sheet has a drawing on it: take it out and put in a new sheet.");
    if (warnings.length) Object.assign(request, { new_sheet: true, sheet: plotterSheet() }); // what the operator confirms here
    showConfirm({
      title: warnings.length ? "Draw it on a new sheet?" : "Draw it on the plotter?",
      text: plotterWords(target),
      warning: warnings.join(" "),
      button: warnings.length ? "The new sheet is in: draw" : "Draw",
      action: () => sendVariant(request),
    });
    return;
  }
  if (!state.plan) return;
  const status = robotOf(state.robot) || {};
  const request = { ...shown(), confirm: true };
  const drawn = (status.drawn || {})[state.job.id];
  const warnings = [];
  if (drawn) warnings.push(`This portrait was drawn already (variant ${drawn.variant}): draw it again on a new sheet?`);
  if (status.sheet) warnings.push(`${sheetWords(status.sheet)} Take it out and put in a new sheet.`);
  if (warnings.length) Object.assign(request, { new_sheet: true, sheet: sheetNumber(status) }); // what the operator confirms here
  showConfirm({
    title: warnings.length ? "Draw it on a new sheet?" : "Draw it on the robot?",
    text: planWords(),
    warning: warnings.join(" "),
    button: warnings.length ? "The new sheet is in: draw" : "Draw",
    action: () => sendVariant(request),
  });
}

function plotterRequest(target) {
  // the plan shown for the values shown (not the Drawing panel's: it may be remade still)
  return { job: target.job, variant: target.variant, plan: target.plan.digest, ...target.setup, confirm: true };
}

function plotterWords(target) {
  const [w, h] = target.plan.size_mm;
  return `Variant ${state.selected}, ${w.toFixed(0)} × ${h.toFixed(0)} mm, planned ` +
    `${minutes(target.plan.planned_s)}, on ${target.where}.`;
}

// Resume on the plotter (the device shown): its unfinished drawing of the variant, with the
// plan it was drawn with (its own set-up, paper and size, kept by the server: not the one
// chosen now; the server refuses another)
async function askPlotterResume() {
  const found = plotterUnfinished(state.status);
  if (!found) return;
  let request = null;
  if (found.plan && found.setup) {
    request = { job: found.job, variant: found.variant, plan: found.plan, ...found.setup, confirm: true };
  } else {
    const target = await sendTargetNow(); // kept without its set-up: the one shown
    if (!target || target.kind !== "plotter") {
      showError(notSentWords());
      return;
    }
    request = plotterRequest(target);
  }
  showConfirm({
    title: "Resume the drawing on the plotter?",
    text: `From ${lineWords(found.vertex, found.vertices)}` +
      (found.setup ? ` on ${setupWords(found.setup)}` : "") +
      (found.left_s != null ? `, about ${minutes(found.left_s)} left.` : "."),
    warning: "Its half-drawn sheet must be in place, exactly where it was.",
    button: "Resume",
    action: () => sendVariant({ ...request, resume: true }),
  });
}

// New sheet on the plotter: its unfinished drawing of the variant drawn again from the start,
// planned for the set-up shown
async function askPlotterNewSheet() {
  const found = plotterUnfinished(state.status);
  if (!found) return;
  const target = await sendTargetNow();
  if (!target || target.kind !== "plotter") {
    showError(notSentWords());
    return;
  }
  const at = found.vertices ? `It stopped at ${lineWords(found.vertex, found.vertices)}. ` : "";
  const sheet = plotterSheet();
  showConfirm({
    title: "Start again on a new sheet?",
    text: plotterWords(target),
    warning: `${at}Take that sheet out and put in a new one: the drawing starts again from its first line.`,
    button: "The new sheet is in: draw from the start",
    action: () => sendVariant({ ...plotterRequest(target), new_sheet: true, sheet }),
  });
}

export function askNewSheet() {
  if (plotterShown()) {
    askPlotterNewSheet();
    return;
  }
  const robot = robotOf(state.robot);
  const found = robot && unfinishedOf(robot, state.job.id, state.selected);
  if (!state.plan || !found) return;
  const sheet = sheetNumber(robot);
  showConfirm({
    title: "Start again on a new sheet?",
    text: planWords(),
    warning: (found.vertices ? `It stopped at ${vertexWords(found.vertex, found.vertices)}. ` : "") +
      "Take that sheet out and put in a new one: the drawing starts again from its first vertex.",
    button: "The new sheet is in: draw from the start",
    action: () => sendVariant({ ...shown(), confirm: true, new_sheet: true, sheet }),
  });
}

export function askResume() {
  if (plotterShown()) {
    askPlotterResume();
    return;
  }
  const status = robotOf(state.robot);
  const found = status && unfinishedOf(status, state.job.id, state.selected);
  if (!state.plan || !found) return;
  const sheet = status.sheet;
  const elsewhere = !sheet || sheet.job !== found.job || sheet.variant !== found.variant;
  showConfirm({
    title: "Resume the drawing?",
    text: `From ${vertexWords(found.vertex, found.vertices)}` +
      (found.left_s != null ? `, about ${minutes(found.left_s)} left.` : "."),
    warning: "Its half-drawn sheet must be in place, exactly where it was" +
      (elsewhere ? ": another sheet has been on the robot since, put this one back first." : "."),
    button: "Resume",
    action: () => sendVariant({ ...shown(), confirm: true, resume: true }),
  });
}

export function confirmed() {
  const action = state.confirming;
  state.confirming = null;
  if (action) action();
}

async function sendVariant(request) {
  clearError();
  try {
    await postJson("/api/robot/send", request); // the stream then shows it, on every page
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

export async function queueJob() {
  if (!state.plan) return;
  const status = robotOf(state.robot) || {};
  const request = shown();
  const drawn = (status.drawn || {})[state.job.id];
  const found = unfinishedOf(status, state.job.id, state.selected);
  const post = () => robotCall(() => postJson("/api/robot/queue", request), "", $("queue-job"));
  if (!drawn && !found) {
    await post();
    return;
  }
  request.new_sheet = true;
  showConfirm({
    title: "Queue it to draw it again?",
    text: planWords(),
    warning: found && found.vertices
      ? `It stopped at ${vertexWords(found.vertex, found.vertices)}: queued, it is drawn again from its first vertex on a new sheet.`
      : `This portrait was drawn already (variant ${drawn ? drawn.variant : state.selected}): queued, it is drawn again on a new sheet.`,
    button: "Queue it",
    action: post,
  });
}

export function leaveQueue() {
  if (state.job) robotCall(() => apiJson(`/api/robot/queue/${state.job.id}`, { method: "DELETE" }));
}

export function sheetReady() {
  const robot = robotOf(state.robot);
  const next = robot && robot.next;
  const sheet = sheetNumber(robot);
  if (next) robotCall(() => postJson("/api/robot/ready", { job: next.job, variant: next.variant, confirm: true, sheet }), "", $("sheet-ready"));
}

export function pauseRobot() {
  const paused = state.robot && state.robot.paused;
  robotCall(() => postJson(paused ? "/api/robot/play" : "/api/robot/pause", {}));
}

export function stopRobot() {
  robotCall(() => postJson("/api/robot/stop", {}), ". Use the robot's emergency stop if it is still moving.");
}

// a request to the robot or its queue; what it changed comes on the stream (a status answered
// here may be older than one pushed meanwhile)
async function robotCall(call, advice = "", button = null) {
  clearError();
  // a double click asks once: the button waits for the answer (then the status decides)
  if (button) button.disabled = true;
  try {
    await call();
  } catch (err) {
    showError(`${err.message}${advice}`);
  } finally {
    if (button) {
      button.disabled = false;
      renderRobot();
    }
  }
}

