// otas-logs tune: edits go to /api/masks (debounced, one request in flight, stale answers dropped);
// window.tuneStats keeps the last timings for people and for the browser tests. Every request
// carries the session's token from the page's URL (docs/tune.md "Who can use it").
"use strict";
const DEBOUNCE_MS = 60;
const TOKEN = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
let info = null, selected = 0, timer = null, inFlight = false, pending = false, keyTime = 0;
window.tuneStats = {
  updates: 0, serverMs: null, encodeMs: null, e2eMs: null, state: null, coverage: {}, refined: null,
};

async function api(path, body) {
  const options = { headers: { "X-Otas-Token": TOKEN } };
  if (body !== undefined) {
    Object.assign(options, { method: "POST", body: JSON.stringify(body) });
    options.headers["Content-Type"] = "application/json";
  }
  const response = await fetch(path, options);
  const answer = await response.json().catch(() => ({ error: response.statusText }));
  if (!response.ok) throw new Error(answer.error || response.statusText);
  return answer;
}

function splitList(text) {
  return text.split(",").map((s) => s.trim()).filter((s) => s.length > 0);
}

function hex(rgb) {
  return "#" + rgb.map((v) => v.toString(16).padStart(2, "0")).join("");
}

function rgb(hexText) {
  return [1, 3, 5].map((i) => parseInt(hexText.slice(i, i + 2), 16));
}

function sliderRange() {
  // minmax scores lie in [0, 1]; absolute ones are cosine differences around 0
  return info.normalization === "minmax" ? [0, 1, 0.01] : [-0.5, 0.5, 0.005];
}

function addClass(name = "", prompts = "") {
  const row = $("class-row").content.firstElementChild.cloneNode(true);
  const count = document.querySelectorAll(".class").length;
  const [lo, hi, step] = sliderRange();
  row.querySelector(".name").value = name;
  row.querySelector(".prompts").value = prompts;
  row.querySelector(".color").value = hex(info.palette[count % info.palette.length]);
  const slider = row.querySelector(".threshold");
  Object.assign(slider, { min: lo, max: hi, step: step, value: info.threshold });
  row.querySelector(".threshold-value").textContent = Number(info.threshold).toFixed(3);
  row.querySelector(".remove").addEventListener("click", () => { row.remove(); changed(); });
  row.addEventListener("input", changed);
  $("classes").appendChild(row);
  return row;
}

function state() {
  const classes = [...document.querySelectorAll(".class")].map((row) => ({
    name: row.querySelector(".name").value.trim(),
    prompts: splitList(row.querySelector(".prompts").value),
    negatives: splitList(row.querySelector(".class-negatives").value),
    threshold: Number(row.querySelector(".threshold").value),
    color: rgb(row.querySelector(".color").value),
  }));
  return { negatives: splitList($("negatives").value), classes: classes };
}

function changed() {
  keyTime = performance.now();
  for (const row of document.querySelectorAll(".class")) {
    row.querySelector(".threshold-value").textContent = Number(row.querySelector(".threshold").value).toFixed(3);
  }
  clearTimeout(timer);
  timer = setTimeout(update, DEBOUNCE_MS);
}

async function update() {
  if (inFlight) { pending = true; return; }  // the answer's follow-up sends the latest state
  inFlight = true;
  const sentKey = keyTime;
  const body = state();
  if ($("refine").checked) body.refine = selected;
  try {
    const answer = await api("/api/masks", body);
    await showMasks(answer);
    $("error").textContent = "";
    const e2e = performance.now() - sentKey;
    Object.assign(window.tuneStats, {
      updates: window.tuneStats.updates + 1, serverMs: answer.compute_ms, encodeMs: answer.encode_ms,
      e2eMs: e2e, state: JSON.stringify(body), coverage: answer.coverage, refined: answer.refined,
    });
    $("stats").textContent = `${info.frames.length} frames: scoring ${answer.compute_ms.toFixed(0)} ms, ` +
      `PNGs ${answer.encode_ms.toFixed(0)} ms, keystroke to masks ${e2e.toFixed(0)} ms`;
  } catch (err) {
    $("error").textContent = String(err.message || err);
  } finally {
    inFlight = false;
    if (pending) { pending = false; update(); }
  }
}

async function showMasks(answer) {
  const images = [];
  document.querySelectorAll("#grid .mask").forEach((img, i) => { img.src = answer.masks[i]; images.push(img); });
  const big = document.querySelector("#selected .mask");
  big.src = answer.masks[selected];
  images.push(big);
  await Promise.all(images.map((img) => img.decode().catch(() => null)));
  const rows = document.querySelectorAll(".class");
  const named = state().classes;
  rows.forEach((row, i) => {
    const name = named[i].name || named[i].prompts[0];
    const value = answer.coverage[name];
    row.querySelector(".coverage").textContent = value === undefined ? "" : (100 * value).toFixed(1) + " %";
  });
}

function frameView(i, big) {
  const div = document.createElement("div");
  div.className = "frame" + (big ? " big" : "");
  const photo = document.createElement("img");
  photo.src = `/api/frame/${i}.jpg?token=${encodeURIComponent(TOKEN)}`;
  // the frame's size before its image loads: no layout shift moves a thumbnail under the pointer
  Object.assign(photo, { width: info.frames[i].width, height: info.frames[i].height });
  photo.alt = `frame ${i}`;
  const mask = document.createElement("img");
  mask.className = "mask";
  mask.alt = "";
  div.append(photo, mask);
  return div;
}

function select(i) {
  selected = i;
  document.querySelectorAll("#grid .frame").forEach((f, j) => f.classList.toggle("active", j === i));
  const big = frameView(i, true);
  big.id = "selected";
  $("selected").replaceWith(big);
  changed();
}

async function save() {
  $("save-status").textContent = "saving...";
  try {
    const answer = await api("/api/save", state());
    $("save-status").textContent = `saved ${answer.classes} classes to ${answer.saved}`;
  } catch (err) {
    $("save-status").textContent = "not saved: " + String(err.message || err);
  }
}

async function start() {
  try {
    info = await api("/api/info");
  } catch (err) {
    $("stats").textContent = "";
    $("error").textContent = String(err.message || err);
    return;
  }
  $("source").textContent = info.source;
  if (info.warning) {
    $("warning").textContent = info.warning;
    $("warning").hidden = false;
  }
  $("out").textContent = info.out;
  info.frames.forEach((_, i) => {
    const view = frameView(i, false);
    view.addEventListener("click", () => select(i));
    $("grid").appendChild(view);
  });
  $("refine").disabled = !info.refine;
  $("refine-note").textContent = info.refine
    ? "the first use loads SAM 2.1; each new frame costs one image pass"
    : "unavailable: " + info.refine_unavailable;
  $("negatives").addEventListener("input", changed);
  $("refine").addEventListener("change", changed);
  $("add-class").addEventListener("click", () => addClass().querySelector(".prompts").focus());
  $("save").addEventListener("click", save);
  // the classes the log was annotated with, or one empty class
  const initial = info.initial || { negatives: [], classes: [] };
  $("negatives").value = initial.negatives.join(", ");
  initial.classes.forEach((c) => {
    const row = addClass(c.name, c.prompts.join(", "));
    row.querySelector(".class-negatives").value = c.negatives.join(", ");
    if (c.color) row.querySelector(".color").value = hex(c.color);
    if (c.threshold !== null) {
      row.querySelector(".threshold").value = c.threshold;
      row.querySelector(".threshold-value").textContent = Number(c.threshold).toFixed(3);
    }
  });
  if (initial.classes.length === 0) addClass();
  select(0);
  if (initial.classes.length > 0) changed();  // their masks at once
  document.body.dataset.ready = "1";
}

start();
