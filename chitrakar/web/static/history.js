// Earlier jobs: the list, newest first, each opened again with a click.

import { $, state } from "./state.js";
import { apiJson, apiUrl } from "./api.js";
import { plural, showError } from "./words.js";
import { openJob } from "./jobs.js";

export function markCurrentJob() {
  for (const item of document.querySelectorAll("#jobs .job")) {
    item.classList.toggle("current", state.job !== null && item.dataset.job === state.job.id);
  }
}

export async function loadJobs() {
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
