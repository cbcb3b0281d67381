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
}

async function takePhoto() {
  const button = $("take-photo");
  button.disabled = true;
  button.textContent = "Taking photo…";
  clearError();
  try {
    const response = await api("/api/camera/capture", { method: "POST" });
    const blob = await response.blob();
    setPhoto(blob, blob.type === "image/png" ? "camera.png" : "camera.jpg");
  } catch (err) {
    showError(err.message, "Check that the camera is on and reachable, then try again.");
  } finally {
    button.disabled = false;
    button.textContent = "Take photo";
  }
}
