// "Download time-lapse": the chosen variant drawn as the chosen device draws it, at the pen's
// width, in the plan's order and pace, with the planned time (GET .../timelapse.gif, or .mp4
// where the server has the video extra). The server makes it on demand (some seconds the
// first time) and keeps it, so the link fetches it first and says so meanwhile.

import { $, state } from "./state.js";
import { apiJson, apiUrl } from "./api.js";
import { deviceQuery, download } from "./drawing.js";

const FORMATS = ["gif", "mp4"];

export async function offerTimelapse() {
  let offered = ["gif"];
  try {
    offered = (await apiJson("/api/timelapse")).formats;
  } catch (err) {
    // an older server: the GIF link says what went wrong when it is used
  }
  for (const fmt of FORMATS) {
    const link = $(`dl-timelapse-${fmt}`);
    link.hidden = !offered.includes(fmt);
    link.href = "#"; // a link to focus; its address is made when it is used
    link.addEventListener("click", (event) => makeTimelapse(event, fmt));
  }
}

async function makeTimelapse(event, fmt) {
  const link = event.currentTarget;
  const job = state.job;
  if (!job || state.selected == null || link.getAttribute("aria-busy") === "true") {
    event.preventDefault();
    return;
  }
  const base = `/api/jobs/${job.id}/variants/${state.selected}`;
  link.href = apiUrl(`${base}/timelapse.${fmt}?${deviceQuery()}`);
  link.setAttribute("aria-busy", "true");
  $("device-text").textContent = "Making the time-lapse (some seconds the first time)…";
  try {
    await download(event); // says on the page why, if it is refused
    if ($("device-text").textContent.startsWith("Making the time-lapse")) {
      $("device-text").textContent = "";
    }
  } finally {
    link.removeAttribute("aria-busy");
  }
}
