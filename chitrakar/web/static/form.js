// The job's settings: the form as the server's table has it, and a job's settings put back.

import { $ } from "./state.js";
import { fillSelect } from "./words.js";

// The form's labels, choices, defaults and limits, as the server's table has them (/api/info).
export function setupForm(fields) {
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

// A job opened again (a reload, the list, ?job=) shows what it was made with: its settings in
// the form and its photo, so it can be generated again with other settings without uploading.
export function offers(select, value) {
  return [...select.options].some((o) => o.value === String(value));
}

export function fillForm(params) {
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
