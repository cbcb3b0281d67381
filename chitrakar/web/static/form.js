// The job's settings: the form as the server's table has it, what it asks for, and a job's
// settings put back.

import { $, state } from "./state.js";
import { fillSelect } from "./words.js";

// The form's number inputs and select boxes by the table's names (the selects' choices and
// every field's label, limits and default come from /api/info).
const NUMBERS = {
  max_size: "max-size",
  seed: "seed",
  person: "person",
  contrast: "contrast",
  white_cutoff: "white-cutoff",
  size_mm: "size",
  pen_mm: "pen",
};
const SELECTS = { frame: "frame", stippler: "stippler", importance: "importance" };
// the looks (issue 29): the style's select, filled and sent like the others
SELECTS.style = "style";

// A field's default on the page: the table's; the size's is the server's drawing size.
function fieldDefault(name, fields) {
  const value = fields[name].default;
  if (value == null && name === "size_mm" && state.info) return state.info.drawing.size_mm;
  return value;
}

// The form's labels, choices, defaults and limits, as the server's table has them (/api/info).
// A time chosen decides the points: the points fields are not asked then.
function pointsByTime() {
  const timed = Boolean($("draw-time").value);
  $("points").disabled = timed;
  $("points-exact").disabled = timed;
}

export function setupForm(fields) {
  $("draw-time").addEventListener("change", pointsByTime);
  for (const span of document.querySelectorAll("[data-field]")) {
    const field = fields[span.dataset.field];
    if (field) span.textContent = field.label;
  }
  for (const [name, id] of Object.entries(SELECTS)) {
    const field = fields[name];
    fillSelect($(id), field.choices, field.default,
      (value) => field.choice_labels[field.choices.indexOf(value)]);
  }
  for (const [name, id] of Object.entries(NUMBERS)) {
    const field = fields[name];
    const input = $(id);
    // an excluded bound (contrast > 0) is one step in: the spinner never offers it
    const [lowOpen, highOpen] = field.open || [false, false];
    const step = field.step || 1;
    input.step = String(step);
    if (field.min !== null) input.min = String(lowOpen ? field.min + step : field.min);
    if (field.max !== null && field.max <= Number.MAX_SAFE_INTEGER) {
      input.max = String(highOpen ? field.max - step : field.max);
    }
    const value = fieldDefault(name, fields);
    if (value !== null) input.value = String(value);
  }
  // any number of points up to the server's limit (the select above offers a few)
  $("points-exact").min = String(fields.points.min);
  $("points-exact").max = String(fields.points.max);
  $("points-exact").placeholder = `as above (up to ${fields.points.max.toLocaleString()})`;
}

// What the form asks for, as the API's form fields: a field left empty is the server's
// default (a fresh seed, the clearest person).
export function formEntries() {
  const entries = [
    ["points", $("points-exact").value || $("points").value],
    ["variants", $("variants").value],
    ["segmenter", $("no-segmenter").checked ? "none" : "mediapipe"],
  ];
  // the sitter's time chooses the points (the server plans the drawing on its device)
  if ($("draw-time").value) entries.push(["draw_time_min", $("draw-time").value]);
  for (const [name, id] of Object.entries(SELECTS)) entries.push([name, $(id).value]);
  for (const [name, id] of Object.entries(NUMBERS)) {
    if ($(id).value) entries.push([name, $(id).value]);
  }
  return entries;
}

// A job opened again (a reload, the list, ?job=) shows what it was made with: its settings in
// the form and its photo, so it can be generated again with other settings without uploading.
export function offers(select, value) {
  return [...select.options].some((o) => o.value === String(value));
}

export function fillForm(params) {
  if (!params) return;
  const fields = state.info ? state.info.fields : {};
  const set = (id, name) => {
    const field = $(id);
    // a job made before the page offered a field: the field's default
    const value = name in params || !fields[name] ? params[name] : fieldDefault(name, fields);
    if (value == null) {
      field.value = "";
      return;
    }
    if (field.tagName === "SELECT" && !offers(field, value)) {
      return; // a value the page does not offer (set through the API): keep the page's
    }
    field.value = String(value);
  };
  // a count the select offers is chosen there; any other in the exact field
  const listed = offers($("points"), params.points);
  if (listed) set("points", "points");
  $("points-exact").value = listed || params.points == null ? "" : String(params.points);
  set("variants", "variants");
  $("draw-time").value = offers($("draw-time"), params.draw_time_min) ? String(params.draw_time_min) : "";
  pointsByTime();
  for (const [name, id] of Object.entries({ ...NUMBERS, ...SELECTS })) set(id, name);
  $("no-segmenter").checked = params.segmenter === "none";
}
