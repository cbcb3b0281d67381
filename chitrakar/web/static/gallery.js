// A finished job's variants: the gallery, the one shown large, and the choice.

import { $, state } from "./state.js";
import { apiUrl, postJson } from "./api.js";
import { clearError, plural, showError } from "./words.js";
import { loadPlan } from "./drawing.js";
import { stopAnimation } from "./preview.js";
import { loadJobs } from "./history.js";

export function renderGallery() {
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
    // the looks (issue 29): the sitter chooses between styles, not only seeds
    if (v.style) addTag(v.style, "style-tag");
    if (tags.childElementCount) card.append(tags);
    card.addEventListener("click", () => select(v.index));
    gallery.append(card);
  }
  const p = job.params;
  // with "How long can you sit?" the points were chosen for the time: the curves' own count
  const points = job.variants.length ? job.variants[0].points : p.points;
  $("gallery-info").textContent =
    `${job.photo_name}: ${plural(job.variants.length, "curve")} of ${points.toLocaleString()} points, ` +
    `seeds ${job.base_seed}…, made in ${job.seconds ?? "?"} s. ` +
    `Each curve is drawn as a ${job.drawing.pen_mm} mm pen draws it on a ` +
    `${job.drawing.size_mm} mm portrait. ` +
    (job.draw_time ? `Points chosen to plan to ${(job.draw_time.planned_s / 60).toFixed(1)} min ` +
      `on the ${job.draw_time.device} (asked ${(job.draw_time.asked_s / 60).toFixed(1)} min). ` : "") +
    (job.likeness_meaning ? `Likeness: ${job.likeness_meaning}.` : "");
}

export function select(index) {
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

export function renderChoice() {
  const chosen = state.job.chosen === state.selected;
  $("choose").hidden = chosen;
  $("chosen-mark").hidden = !chosen;
  $("drawing").hidden = !chosen;
  if (chosen) loadPlan();
}

export async function choose() {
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
