// The labelling page: one clock plays both clips; answers go to the run's queue at once.
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
const tab = Math.random().toString(36).slice(2) + Date.now().toString(36);
const $ = (id) => document.getElementById(id);
let current = null; // the query shown: {id, frames, fps, images: [Image, Image]}
let busy = false;

async function call(path, body) {
  const init = { headers: { "X-Battle-Token": token }, cache: "no-store" };
  if (body !== undefined) {
    init.method = "POST";
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(Object.assign({ tab }, body));
  }
  const response = await fetch(path, init);
  const data = await response.json();
  return { ok: response.ok, status: response.status, data };
}

function loadImage(url) {
  return new Promise((resolve, reject) => {
    const image = new Image();
    image.onload = () => resolve(image);
    image.onerror = () => reject(new Error("clip failed to load"));
    image.src = url;
  });
}

function setButtons(enabled) {
  for (const id of ["left", "equal", "right", "skip"]) $(id).disabled = !enabled;
}

function showProgress(state) {
  const budget = state.budget || 0;
  $("description").textContent = "target behaviour: " + (state.description || "(no description)");
  $("progress").textContent =
    `labels given: ${state.given} of ${budget} (this round: ${state.round.answered} of ${state.round.size})`;
  $("bar").style.width = budget ? `${Math.min(100, (100 * state.given) / budget)}%` : "0";
}

async function refresh() {
  const { ok, data } = await call(`/api/state?tab=${tab}`);
  if (!ok) { $("status").textContent = data.error || "error"; return; }
  showProgress(data);
  const q = data.query;
  if (q === null && data.rendering) {
    $("status").textContent = "rendering the next clips\u2026";
    setTimeout(refresh, 200);
    return;
  }
  if (q === null) {
    current = null;
    setButtons(false);
    const done = data.budget && data.given >= data.budget;
    $("status").textContent = done ? "All labels given. Thank you!" : "Waiting for the run's next query round\u2026";
    document.body.dataset.state = done ? "done" : "waiting";
    setTimeout(refresh, 1000);
    return;
  }
  if (current && current.id === q.id) { setButtons(true); return; }
  $("seg0").textContent = `(segment ${q.seg0})`;
  $("seg1").textContent = `(segment ${q.seg1})`;
  if (!q.clips) {
    current = { id: q.id, frames: 0, fps: q.fps, images: [] };
    $("status").textContent = `query ${q.id}: no clip (this run recorded no simulator states)`;
  } else {
    const images = await Promise.all([0, 1].map((s) => loadImage(`/clip/${q.id}/${s}?token=${token}`)));
    current = { id: q.id, frames: q.frames, fps: q.fps, images };
    $("status").textContent = `query ${q.id}: which side does it better?`;
  }
  document.body.dataset.state = "query";
  document.body.dataset.query = String(q.id);
  setButtons(true);
}

async function answer(choice) {
  if (busy || current === null) return;
  busy = true;
  setButtons(false);
  try {
    const { ok, data } = await call("/api/answer", { query: current.id, choice });
    $("status").textContent = ok ? `query ${current.id}: ${choice}` : data.error;
    current = null;
    await refresh();
  } finally { busy = false; }
}

async function undo() {
  if (busy) return;
  busy = true;
  try {
    const { ok, data } = await call("/api/undo", {});
    current = null;
    await refresh();
    if (!ok) $("status").textContent = data.error;
  } finally { busy = false; }
}

function draw(now) {
  if (current && current.frames > 0) {
    const frame = Math.floor((now / 1000) * current.fps) % current.frames; // one clock, both clips
    current.images.forEach((image, side) => {
      const canvas = $(`clip${side}`);
      const w = image.width;
      canvas.getContext("2d").drawImage(image, 0, frame * w, w, w, 0, 0, canvas.width, canvas.height);
    });
  }
  requestAnimationFrame(draw);
}

const KEYS = { ArrowLeft: "left", a: "left", ArrowRight: "right", d: "right", ArrowDown: "equal", e: "equal", "=": "equal", s: "skip", " ": "skip" };
document.addEventListener("keydown", (event) => {
  if (event.ctrlKey || event.metaKey || event.altKey) return;
  if (event.key in KEYS) { event.preventDefault(); answer(KEYS[event.key]); }
  else if (event.key === "u" || event.key === "z" || event.key === "Backspace") { event.preventDefault(); undo(); }
});
for (const button of document.querySelectorAll("button[data-choice]")) {
  button.addEventListener("click", () => answer(button.dataset.choice));
}
$("undo").addEventListener("click", undo);
setButtons(false);
requestAnimationFrame(draw);
refresh();
