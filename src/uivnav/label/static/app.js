// UIVNav labeller: plain JS, no build step. Talks to the JSON API of uivnav/label/server.py.
"use strict";

const CENTER = 3;
const params = new URLSearchParams(location.search);
const S = {
  annotator: params.get("annotator"),
  ids: [], labels: {}, counts: {}, total: 0,
  yawLabels: [], pitchLabels: [],
  idx: 0, yaw: CENTER, pitch: CENTER, dir: 1,
  showRgb: true, prefetch: 8, ready: false,
  cache: new Map(), bad: {}, problems: [],
  pending: 0, showToken: 0, timings: [], drawn: null,
};
window.uivnav = S; // inspected by the browser test

const $ = (id) => document.getElementById(id);
let queue = Promise.resolve();

function enqueue(fn) {
  // Requests go out one after another, so an undo never overtakes the label it retracts.
  S.pending += 1;
  const p = queue.then(fn);
  queue = p.catch(() => {}).finally(() => { S.pending -= 1; });
  return p;
}

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  };
  const r = await fetch(path, opts);
  const data = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(data.detail || `HTTP ${r.status}`);
  return data;
}

// --- images: fetched by index, decoded once, kept for the frames around the current one -----
function fetchImage(i, kind) {
  const key = `${i}:${kind}`;
  if (!S.cache.has(key)) {
    const p = fetch(`/api/frames/${i}/${kind}.png`).then(async (r) => {
      if (!r.ok) {
        const d = await r.json().catch(() => ({}));
        throw new Error(d.detail || `HTTP ${r.status}`);
      }
      return createImageBitmap(await r.blob());
    });
    p.catch((err) => { if (kind === "ir") markBad(i, err.message); });
    S.cache.set(key, p);
  }
  return S.cache.get(key);
}

function prefetch(i) {
  // The next frames in the direction of travel, and the one behind (for Back and undo).
  const kinds = S.showRgb ? ["ir", "rgb"] : ["ir"];
  const wanted = [i - S.dir];
  for (let k = 1; k <= S.prefetch; k++) wanted.push(i + k * S.dir);
  wanted.filter((j) => j >= 0 && j < S.total).forEach((j) => kinds.forEach((k) => fetchImage(j, k)));
  for (const [key, p] of S.cache) {
    const j = Number(key.split(":")[0]);
    if (Math.abs(j - i) > 3 * S.prefetch + 2) {
      S.cache.delete(key);
      p.then((bmp) => bmp.close(), () => {});
    }
  }
}

function markBad(i, message) {
  if (S.bad[i]) return;
  S.bad[i] = message;
  S.problems.push(`frame ${S.ids[i]}: ${message}`);
  renderProblems();
}

// --- drawing ---------------------------------------------------------------------------------
function drawBitmap(canvas, bmp) {
  const scale = Math.max(1, Math.floor(960 / bmp.width));
  if (canvas.width !== bmp.width * scale || canvas.height !== bmp.height * scale) {
    canvas.width = bmp.width * scale;
    canvas.height = bmp.height * scale;
    canvas.style.aspectRatio = `${bmp.width} / ${bmp.height}`;
  }
  const ctx = canvas.getContext("2d");
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(bmp, 0, 0, canvas.width, canvas.height);
}

function drawMessage(canvas, text) {
  const ctx = canvas.getContext("2d");
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.fillStyle = "#e0605a";
  ctx.font = `${Math.round(canvas.width / 28)}px system-ui, sans-serif`;
  ctx.textAlign = "center";
  ctx.fillText(text, canvas.width / 2, canvas.height / 2);
}

function drawOverlay() {
  // The chosen command drawn on the IR: a heading arrow (angle ×3 for visibility) and a pitch gauge.
  const ir = $("ir"), ov = $("overlay");
  ov.width = ir.width; ov.height = ir.height; ov.style.aspectRatio = ir.style.aspectRatio;
  const ctx = ov.getContext("2d"), w = ov.width, h = ov.height;
  ctx.clearRect(0, 0, w, h);
  const turn = (CENTER - S.yaw) * (Math.PI / 12); // right turns point right
  const x0 = w / 2, y0 = h * 0.97, len = h * 0.28;
  const x1 = x0 + len * Math.sin(turn), y1 = y0 - len * Math.cos(turn);
  ctx.lineCap = "round";
  for (const [width, colour] of [[h / 40, "rgba(0,0,0,0.55)"], [h / 90, "#f0a03c"]]) {
    ctx.strokeStyle = colour; ctx.lineWidth = width;
    ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
    const a = Math.atan2(y1 - y0, x1 - x0), head = h / 22;
    ctx.beginPath();
    ctx.moveTo(x1 - head * Math.cos(a - 0.5), y1 - head * Math.sin(a - 0.5));
    ctx.lineTo(x1, y1);
    ctx.lineTo(x1 - head * Math.cos(a + 0.5), y1 - head * Math.sin(a + 0.5));
    ctx.stroke();
  }
  const gx = w * 0.965, gy = h / 2, step = h / 16;
  ctx.fillStyle = "rgba(0,0,0,0.5)";
  ctx.fillRect(gx - w * 0.012, gy - 3.6 * step, w * 0.024, 7.2 * step);
  ctx.fillStyle = "#f0a03c";
  const py = gy + (S.pitch - CENTER) * step; // up is drawn up
  ctx.beginPath();
  ctx.arc(gx, py, w * 0.011, 0, 2 * Math.PI);
  ctx.fill();
}

// --- rendering the page state ----------------------------------------------------------------
function labelText(y, p) { return `yaw ${S.yawLabels[y]}, pitch ${S.pitchLabels[p]}`; }

function setStatus(text, kind = "") {
  const el = $("status");
  el.textContent = text;
  el.className = `status ${kind}`;
}

function renderSelection() {
  document.querySelectorAll("#yaw-buttons button").forEach((b) => {
    b.classList.toggle("selected", Number(b.dataset.cls) === S.yaw);
  });
  document.querySelectorAll("#pitch-buttons button").forEach((b) => {
    b.classList.toggle("selected", Number(b.dataset.cls) === S.pitch);
  });
  const lab = S.labels[S.ids[S.idx]];
  $("current-label").textContent = lab ? `you labelled this frame: ${labelText(lab[0], lab[1])}` : "";
  drawOverlay();
}

function renderProgress() {
  const mine = S.counts[S.annotator] || 0;
  $("bar-fill").style.width = `${S.total ? (100 * mine) / S.total : 0}%`;
  const others = Object.entries(S.counts).filter(([a]) => a !== S.annotator);
  const parts = [`${S.annotator} ${mine} / ${S.total}`].concat(
    others.map(([a, n]) => `${a} ${n} / ${S.total}`));
  $("progress-text").textContent = parts.join(" · ");
}

function renderProblems() {
  const ul = $("problems");
  ul.innerHTML = "";
  if (!S.problems.length) {
    ul.innerHTML = '<li class="none">none</li>';
    return;
  }
  S.problems.slice(-50).forEach((p) => {
    const li = document.createElement("li");
    li.textContent = p;
    ul.appendChild(li);
  });
}

function buildButtons() {
  // Yaw buttons run from the leftmost turn (class 6) to the rightmost (class 0): key 1..7.
  const yaw = $("yaw-buttons");
  for (let k = 1; k <= 7; k++) {
    const cls = 7 - k;
    const b = document.createElement("button");
    b.dataset.cls = cls;
    b.innerHTML = `${S.yawLabels[cls]}<span class="key">${k}</span>`;
    b.addEventListener("click", () => setYaw(cls));
    yaw.appendChild(b);
  }
  // Pitch buttons run from 15° up (class 0) to 15° down (class 6): keys ⇧1..⇧7.
  const pitch = $("pitch-buttons");
  for (let cls = 0; cls < 7; cls++) {
    const b = document.createElement("button");
    b.dataset.cls = cls;
    b.innerHTML = `${S.pitchLabels[cls]}<span class="key">⇧${cls + 1}</span>`;
    b.addEventListener("click", () => setPitch(cls));
    pitch.appendChild(b);
  }
}

// --- navigation and labelling ----------------------------------------------------------------
function stepFrom(i, dir) {
  let j = i + dir;
  while (j >= 0 && j < S.total && S.bad[j]) j += dir;
  return j >= 0 && j < S.total ? j : null;
}

function show(i, t0 = null) {
  S.idx = i;
  const fid = S.ids[i];
  [S.yaw, S.pitch] = S.labels[fid] || [CENTER, CENTER];
  $("frame-name").textContent = `frame ${i + 1} / ${S.total} · ${fid}`;
  renderSelection();
  const token = ++S.showToken;
  fetchImage(i, "ir").then((bmp) => {
    if (token !== S.showToken) return;
    drawBitmap($("ir"), bmp);
    drawOverlay();
    S.drawn = i;
    if (t0 !== null) {
      const ms = performance.now() - t0;
      S.timings.push(ms);
      $("frame-name").textContent += ` · shown in ${ms.toFixed(0)} ms`;
    }
  }, (err) => {
    if (token !== S.showToken) return;
    drawMessage($("ir"), "corrupt frame — skipped");
    setStatus(`frame ${fid} skipped: ${err.message}`, "error");
    const j = stepFrom(i, S.dir) ?? stepFrom(i, -S.dir);
    if (j !== null) show(j, t0);
  });
  if (S.showRgb) {
    fetchImage(i, "rgb").then((bmp) => {
      if (token === S.showToken) drawBitmap($("rgb"), bmp);
    }, () => { if (token === S.showToken) drawMessage($("rgb"), "RGB unavailable"); });
  }
  prefetch(i);
}

function setYaw(cls) { S.yaw = Math.max(0, Math.min(6, cls)); renderSelection(); }
function setPitch(cls) { S.pitch = Math.max(0, Math.min(6, cls)); renderSelection(); }

function confirmLabel() {
  const i = S.idx;
  if (!S.ready || S.bad[i]) return;
  const fid = S.ids[i], y = S.yaw, p = S.pitch;
  S.labels[fid] = [y, p];
  const t0 = performance.now();
  enqueue(() => api("/api/label", { frame_id: fid, yaw_class: y, pitch_class: p, annotator: S.annotator }))
    .then((r) => {
      S.counts = r.counts;
      renderProgress();
      setStatus(`saved ${fid}: ${labelText(y, p)}`, "ok");
    }, (err) => {
      delete S.labels[fid];
      setStatus(`NOT saved ${fid}: ${err.message}`, "error");
      if (S.idx === i) renderSelection();
    });
  S.dir = 1;
  const j = stepFrom(i, 1);
  if (j === null) {
    renderSelection();
    setStatus("that was the last frame; press j for frames still unlabelled", "ok");
    return;
  }
  show(j, t0);
}

function undo() {
  if (!S.ready) return;
  enqueue(() => api("/api/undo", { annotator: S.annotator })).then((r) => {
    delete S.labels[r.frame_id];
    S.counts = r.counts;
    renderProgress();
    if (r.index !== null && r.index !== undefined) {
      show(r.index);
      setYaw(r.yaw_class);
      setPitch(r.pitch_class);
    }
    setStatus(`undone: ${r.frame_id} (was ${labelText(r.yaw_class, r.pitch_class)})`, "ok");
  }, (err) => setStatus(err.message, "error"));
}

function move(dir) {
  if (!S.ready) return;
  S.dir = dir;
  const j = stepFrom(S.idx, dir);
  if (j === null) setStatus(dir > 0 ? "this is the last frame" : "this is the first frame");
  else show(j);
}

function jumpUnlabelled() {
  if (!S.ready) return;
  for (let k = 1; k <= S.total; k++) {
    const j = (S.idx + k) % S.total;
    if (!S.bad[j] && !S.labels[S.ids[j]]) {
      S.dir = 1;
      show(j);
      return;
    }
  }
  setStatus("every frame is labelled", "ok");
}

function toggleRgb() {
  S.showRgb = !S.showRgb;
  $("rgb-view").classList.toggle("hidden", !S.showRgb);
  if (S.ready) show(S.idx);
}

document.addEventListener("keydown", (e) => {
  if (e.ctrlKey || e.metaKey || e.altKey) return;
  const digit = /^(Digit|Numpad)([1-7])$/.exec(e.code);
  if (digit) {
    const k = Number(digit[2]);
    if (e.shiftKey && digit[1] === "Digit") setPitch(k - 1);
    else setYaw(7 - k);
    e.preventDefault();
    return;
  }
  const actions = {
    ArrowLeft: () => setYaw(S.yaw + 1),
    ArrowRight: () => setYaw(S.yaw - 1),
    ArrowUp: () => setPitch(S.pitch - 1),
    ArrowDown: () => setPitch(S.pitch + 1),
    Enter: () => { if (!e.repeat) confirmLabel(); },
    Backspace: () => { if (!e.repeat) undo(); },
    u: () => { if (!e.repeat) undo(); },
    n: () => move(1),
    p: () => move(-1),
    j: jumpUnlabelled,
    t: toggleRgb,
  };
  const fn = actions[e.key] || actions[e.key.toLowerCase()];
  if (fn) {
    e.preventDefault();
    fn();
  }
});

async function init() {
  buildActions();
  try {
    const q = S.annotator ? `?annotator=${encodeURIComponent(S.annotator)}` : "";
    const st = await api(`/api/state${q}`);
    Object.assign(S, {
      annotator: st.annotator, ids: st.frame_ids, labels: st.labels, counts: st.counts,
      total: st.total, yawLabels: st.yaw_labels, pitchLabels: st.pitch_labels,
      prefetch: st.prefetch, problems: st.problems.slice(),
    });
    $("dataset").textContent = `${st.name} · ${st.total} frames`;
    $("annotator").textContent = st.annotator;
    buildButtons();
    // Clicks must not leave focus on a button, or Enter would also "click" it.
    document.querySelectorAll("button").forEach((b) => {
      b.addEventListener("mousedown", (e) => e.preventDefault());
    });
    renderProgress();
    renderProblems();
    S.ready = true;
    show(st.resume);
    setStatus(Object.keys(st.labels).length
      ? `resumed at your first unlabelled frame (${st.resume + 1})` : "ready", "ok");
  } catch (err) {
    setStatus(`cannot load the dataset: ${err.message}`, "error");
  }
}

function buildActions() {
  $("btn-confirm").addEventListener("click", confirmLabel);
  $("btn-undo").addEventListener("click", undo);
  $("btn-prev").addEventListener("click", () => move(-1));
  $("btn-skip").addEventListener("click", () => move(1));
  $("btn-jump").addEventListener("click", jumpUnlabelled);
  $("btn-rgb").addEventListener("click", toggleRgb);
}

init();
