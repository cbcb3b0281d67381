// The display: the line as the robot (or the Studio's plotter) draws it, for the sitter and
// the audience.
//
// It follows whatever the drawing device draws (the status pushed on /api/robot/events): the
// plan that device draws (the one its status names: the plotter's on the paper and size the
// Studio's page chose, the robot's on its sheet), its size and planned time in words as the
// Studio's page says them, the drawn part in ink at the pen's width, the rest faint, the pen
// at the vertex the device has got to in that plan, and the time left, which the server holds
// still while the drawing is paused.

import { $, state } from "./state.js";
import { apiJson, apiUrl, readToken } from "./api.js";
import { clock, minutes, planSize, planWhere } from "./words.js";

const sheet = { key: null, path: null, points: null, pen: 1, drawn: 0, loading: null };

function words(status) {
  const what = status.moves ? ` ${Math.round((100 * (status.move || 0)) / status.moves)} %` : "";
  const left = status.left_s == null ? "" : `, about ${clock(status.left_s)} left`;
  switch (status.state) {
    case "idle":
      return status.reachable === false ? "The robot cannot be reached" : waiting(status);
    case "sending":
      if (!status.program) return "Starting…";
      return status.paused ? `Paused at${what}${left}` : `Drawing:${what}${left}`;
    case "stopping":
      return "Stopping…";
    case "done":
      return `Finished in ${clock(status.elapsed_s || 0)}`;
    case "stopped":
      return `Stopped at${what}: the pen is lifted`;
    default:
      return "The drawing stopped with a problem: ask the operator";
  }
}

// Nothing drawn now: who is next, or a drawing left unfinished the operator will resume.
function waiting(status) {
  const names = status.names || {};
  if (status.hold) return `The robot is ${status.hold.what}: the operator will see to it`;
  if ((status.unfinished || []).length) return "A drawing was stopped: it goes on once the operator resumes it";
  if (status.next) return `Next: ${names[status.next.job] || "the next portrait"}, once a new sheet is in`;
  return "Waiting for the next portrait";
}

// The query of the plan the device draws: the set-up its status names (what Send confirmed;
// a plotter's drawing restored after a restart names the set-up kept with it). One restored
// from a session kept without it names none: its plotter's device on its own paper, the
// nearest known.
function planQuery(status) {
  if (status.setup) return new URLSearchParams(status.setup).toString();
  if (status.kind === "plotter" && status.device) return new URLSearchParams({ device: status.device }).toString();
  return ""; // the configured set-up: the robot's sheet
}

async function loadSheet(status) {
  const query = planQuery(status);
  const key = `${status.job}/${status.variant}?${query}`;
  if (sheet.key === key) return sheet.loading;
  sheet.key = key;
  $("plan-words").textContent = "";
  sheet.loading = (async () => {
    const base = `/api/jobs/${status.job}/variants/${status.variant}/plan`;
    const [plan, job] = await Promise.all([
      apiJson(query ? `${base}?${query}` : base),
      apiJson(`/api/jobs/${status.job}`),
    ]);
    if (sheet.key !== key) return; // another drawing started meanwhile
    const pen = (job.drawing && job.drawing.pen_mm) || 0.5;
    layout(plan.preview.path_mm, pen);
    $("sheet").dataset.plan = plan.digest;
    $("sheet").dataset.vertices = String(plan.preview.path_mm.length);
    // as the Studio's Drawing panel says it
    $("plan-words").textContent =
      `${planSize(plan)} on ${planWhere(plan, status.kind !== "plotter")} · planned ${minutes(plan.planned_s)}`;
  })();
  return sheet.loading;
}

function layout(path, penMm) {
  let minX = Infinity, minY = Infinity, maxX = -Infinity, maxY = -Infinity;
  for (const [x, y] of path) {
    minX = Math.min(minX, x); maxX = Math.max(maxX, x);
    minY = Math.min(minY, y); maxY = Math.max(maxY, y);
  }
  const canvas = $("sheet");
  const box = $("display").getBoundingClientRect();
  const ratio = window.devicePixelRatio || 1;
  const room = [box.width * 0.96, (box.height - 160) * 0.96]; // the words and the bar below
  const pad = 16;
  const w = Math.max(maxX - minX, 1e-6), h = Math.max(maxY - minY, 1e-6);
  const scale = Math.min((room[0] - 2 * pad) / w, (room[1] - 2 * pad) / h);
  const cssW = Math.round(w * scale + 2 * pad), cssH = Math.round(h * scale + 2 * pad);
  for (const layer of [canvas, $("pen")]) {
    layer.width = cssW * ratio;
    layer.height = cssH * ratio;
    layer.style.width = `${cssW}px`;
    layer.style.height = `${cssH}px`;
  }
  sheet.path = path; // mm, on the paper
  // y up on the sheet, down on the screen
  sheet.points = path.map(([x, y]) => [(pad + (x - minX) * scale) * ratio, (pad + (maxY - y) * scale) * ratio]);
  sheet.pen = Math.max(1, penMm * scale * ratio);
  sheet.drawn = -1;
}

function paint(upTo) {
  const { points } = sheet;
  if (!points) return;
  const ctx = $("sheet").getContext("2d");
  const last = Math.min(Math.max(0, upTo), points.length - 1);
  if (last < sheet.drawn || sheet.drawn < 0) {
    // from the start: the whole line faint, then the part drawn so far
    ctx.clearRect(0, 0, ctx.canvas.width, ctx.canvas.height);
    ctx.lineJoin = ctx.lineCap = "round";
    ctx.strokeStyle = "rgba(60, 50, 40, 0.12)";
    ctx.lineWidth = Math.max(1, sheet.pen * 0.5);
    stroke(ctx, 0, points.length - 1);
    sheet.drawn = 0;
  }
  ctx.strokeStyle = "#1d1a17";
  ctx.lineWidth = sheet.pen;
  if (last > sheet.drawn) stroke(ctx, sheet.drawn, last);
  sheet.drawn = last;
  $("sheet").dataset.vertex = String(last);
  $("pen").dataset.at = sheet.path[last].join(","); // where on the paper (mm)
  // the pen: a ring where the device has got to, on its own layer above the ink
  const pen = $("pen").getContext("2d");
  pen.clearRect(0, 0, pen.canvas.width, pen.canvas.height);
  const [x, y] = points[last];
  pen.strokeStyle = "#c0392b";
  pen.lineWidth = Math.max(1.5, sheet.pen * 0.6);
  pen.beginPath();
  pen.arc(x, y, Math.max(5, sheet.pen * 3), 0, 2 * Math.PI);
  pen.stroke();
}

function stroke(ctx, from, to) {
  const { points } = sheet;
  ctx.beginPath();
  ctx.moveTo(points[from][0], points[from][1]);
  for (let i = from + 1; i <= to; i++) ctx.lineTo(points[i][0], points[i][1]);
  ctx.stroke();
}

async function show(status) {
  const caption = $("caption");
  caption.textContent = words(status);
  caption.dataset.state = status.state === "idle" && status.reachable === false ? "unreachable" : status.state;
  const share = status.state === "done" ? 1 : status.moves ? (status.move || 0) / status.moves : 0;
  $("bar-fill").style.width = `${Math.round(share * 100)}%`;
  if (status.job == null || status.variant == null) return;
  try {
    await loadSheet(status);
  } catch (err) {
    caption.textContent = `${words(status)} (the drawing cannot be shown: ${err.message})`;
    return;
  }
  paint(status.state === "done" ? sheet.points.length - 1 : status.move || 0);
}

function listen() {
  const events = new EventSource(apiUrl("/api/robot/events"));
  let latest = Promise.resolve();
  events.addEventListener("robot", (event) => {
    const status = JSON.parse(event.data);
    document.body.dataset.version = event.lastEventId;
    // in order: a slow plan fetch must not let an older status paint over a newer one
    latest = latest.then(() => show(status));
  });
  events.onerror = () => {
    $("caption").textContent = "Reconnecting to the Studio…";
    $("caption").dataset.state = "unreachable";
  };
}

$("fullscreen").addEventListener("click", () => document.documentElement.requestFullscreen?.());
document.addEventListener("keydown", (event) => {
  if (event.key === "f" || event.key === "F") document.documentElement.requestFullscreen?.();
});
window.addEventListener("resize", () => {
  sheet.key = null; // laid out again for the new size at the next status
});
state.token = readToken();
listen();
