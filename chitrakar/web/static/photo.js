// The photo: chosen, dropped or taken with the camera, shown before it is uploaded.

import { $, state } from "./state.js";
import { api } from "./api.js";
import { clearError, showError } from "./words.js";

export function setPhoto(blob, name, { keepError = false } = {}) {
  if (!keepError) clearError();
  const limit = state.info ? state.info.limits.upload_bytes : 25 * 2 ** 20;
  if (blob.size > limit) {
    // the photo shown before is not the one chosen now: Generate must not send it
    clearPhoto();
    showError(`The photo is larger than ${Math.round(limit / 2 ** 20)} MB; use a smaller one.`);
    return;
  }
  if (state.fileUrl) URL.revokeObjectURL(state.fileUrl);
  state.file = blob;
  state.fileName = name;
  state.fileUrl = URL.createObjectURL(blob);
  $("photo-preview").src = state.fileUrl;
  $("photo-preview").hidden = false;
  $("drop-text").hidden = true;
  $("photo-name").textContent = name;
  $("change-photo").hidden = false;
  $("generate").disabled = false;
}

export function clearPhoto() {
  if (state.fileUrl) URL.revokeObjectURL(state.fileUrl);
  state.file = state.fileUrl = null;
  state.photoJob = null;
  $("photo-preview").hidden = true;
  $("drop-text").hidden = false;
  $("photo-name").textContent = "";
  $("photo-input").value = ""; // the next sitter's file is taken even if its name is the same
  $("change-photo").hidden = true;
  $("generate").disabled = true;
}

export function setupPhoto() {
  const drop = $("drop");
  const input = $("photo-input");
  input.addEventListener("change", () => {
    if (input.files && input.files[0]) setPhoto(input.files[0], input.files[0].name);
  });
  for (const type of ["dragenter", "dragover"]) {
    drop.addEventListener(type, (event) => {
      event.preventDefault();
      drop.classList.add("over");
    });
  }
  for (const type of ["dragleave", "drop"]) {
    drop.addEventListener(type, () => drop.classList.remove("over"));
  }
  drop.addEventListener("drop", (event) => {
    event.preventDefault();
    const file = event.dataTransfer && event.dataTransfer.files[0];
    if (file) setPhoto(file, file.name);
  });
  drop.addEventListener("keydown", (event) => {
    if (event.key === "Enter" || event.key === " ") input.click();
  });
  $("change-photo").addEventListener("click", () => input.click());
  $("take-photo").addEventListener("click", takePhoto);
  // the browser's own camera (a webcam, a tablet's front camera): where the page may use one
  $("webcam-start").hidden = !webcamOffered();
  $("webcam-start").addEventListener("click", startWebcam);
  $("webcam-shoot").addEventListener("click", shootWebcam);
  $("webcam-cancel").addEventListener("click", stopWebcam);
}

function webcamOffered() {
  return Boolean(navigator.mediaDevices && navigator.mediaDevices.getUserMedia);
}

// Seconds counted down before the browser's camera takes the photo (time to sit still).
const COUNTDOWN_S = 3;
let webcamStream = null;

async function startWebcam() {
  clearError();
  if (!window.isSecureContext) {
    showError(
      "This browser lets a page use its camera only over https or on localhost.",
      "Start the Studio with chitrakar serve --ssl-certfile CERT --ssl-keyfile KEY, or open it on this machine.",
    );
    return;
  }
  try {
    webcamStream = await navigator.mediaDevices.getUserMedia({
      video: { facingMode: "user", width: { ideal: 1280 }, height: { ideal: 960 } },
      audio: false,
    });
  } catch (err) {
    showError(`The camera could not be opened: ${err.message || err.name}`,
      "Allow the camera for this page (the icon in the address bar), or choose a file.");
    return;
  }
  $("webcam").srcObject = webcamStream;
  $("viewfinder").hidden = false;
  $("drop").hidden = true;
  $("webcam-start").hidden = true;
}

export function stopWebcam() {
  if (webcamStream) for (const track of webcamStream.getTracks()) track.stop();
  webcamStream = null;
  $("webcam").srcObject = null;
  $("viewfinder").hidden = true;
  $("countdown").hidden = true;
  $("drop").hidden = false;
  $("webcam-start").hidden = !webcamOffered();
  $("webcam-shoot").disabled = false;
}

function tick(text) {
  $("countdown").textContent = text;
  return new Promise((resolve) => setTimeout(resolve, 1000));
}

async function shootWebcam() {
  const video = $("webcam");
  $("webcam-shoot").disabled = true;
  $("countdown").hidden = false;
  for (let k = COUNTDOWN_S; k > 0; k--) await tick(String(k));
  $("countdown").hidden = true;
  if (!webcamStream) return; // cancelled meanwhile (Cancel, or Next sitter)
  if (!video.videoWidth) {
    $("webcam-shoot").disabled = false;
    showError("The camera gave no picture.", "Try again, or choose a file.");
    return;
  }
  // the frame as the camera sees it (not mirrored like the viewfinder): the sitter drawn
  // as others see them
  const canvas = document.createElement("canvas");
  canvas.width = video.videoWidth;
  canvas.height = video.videoHeight;
  canvas.getContext("2d").drawImage(video, 0, 0);
  const blob = await new Promise((resolve) => canvas.toBlob(resolve, "image/jpeg", 0.92));
  stopWebcam();
  setPhoto(blob, `camera-${datedName()}.jpg`);
}

// 2026-12-24-1405: a camera photo's name says when it was taken (every visitor's is not "camera.jpg")
export function datedName(when = new Date()) {
  const two = (n) => String(n).padStart(2, "0");
  return `${when.getFullYear()}-${two(when.getMonth() + 1)}-${two(when.getDate())}-` +
    `${two(when.getHours())}${two(when.getMinutes())}${two(when.getSeconds())}`;
}

async function takePhoto() {
  const button = $("take-photo");
  button.disabled = true;
  button.textContent = "Taking photo…";
  clearError();
  try {
    const response = await api("/api/camera/capture", { method: "POST" });
    const blob = await response.blob();
    // named by the server's clock (the booth's), which names the job by it too
    const given = /filename="([^"]+)"/.exec(response.headers.get("Content-Disposition") || "");
    setPhoto(blob, given ? given[1] : `camera-${datedName()}.${blob.type === "image/png" ? "png" : "jpg"}`);
  } catch (err) {
    showError(err.message, "Check that the camera is on and reachable, then try again.");
  } finally {
    button.disabled = false;
    button.textContent = "Take photo";
  }
}
