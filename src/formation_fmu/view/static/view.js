// The formation view: the samples of formation_fmu/view/model.py drawn on two canvases.
// Live: a WebSocket at /ws sends "init" (layout, history, status), then "update"s.
// Replay: one "init" with every sample; the slider picks the time drawn.
"use strict";

const COLORS = ["#000000", "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
                "#e377c2", "#17becf", "#bcbd22"];
const MODE_LABELS = ["connected", "hold", "safe stop"];

const view = {
  ready: false, mode: null, layout: null, samples: [], status: {}, cursor: -1,
  drawn: [], robots: [], messages: 0, connected: false,
};
window.formationView = view;

function color(i) { return COLORS[i % COLORS.length]; }
function fmt(v, digits, unit) {
  if (v === null || v === undefined || Number.isNaN(v)) return "-";
  return Number(v).toFixed(digits) + (unit || "");
}
function $(id) { return document.getElementById(id); }

// -- drawing ---------------------------------------------------------------------------
let pending = false;
function schedule() {
  if (pending) return;
  pending = true;
  const go = () => { pending = false; draw(); };
  if (document.hidden) setTimeout(go, 30); else requestAnimationFrame(go);
}

function bounds(samples) {
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const s of samples) {
    for (const p of s.p) {
      if (p[0] === null || p[1] === null) continue;
      x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]);
      y0 = Math.min(y0, p[1]); y1 = Math.max(y1, p[1]);
    }
  }
  if (!Number.isFinite(x0)) return [-1, 1, -1, 1];
  const pad = 0.08 * Math.max(x1 - x0, y1 - y0, 0.5);
  return [x0 - pad, x1 + pad, y0 - pad, y1 + pad];
}

function drawPaths(upto) {
  const cv = $("paths"), g = cv.getContext("2d");
  const W = cv.width, H = cv.height;
  g.clearRect(0, 0, W, H);
  const s = view.samples;
  if (!view.layout || upto < 0) return [];
  const [x0, x1, y0, y1] = bounds(s);
  const k = Math.min((W - 20) / (x1 - x0), (H - 20) / (y1 - y0));
  const ox = (W - k * (x1 - x0)) / 2, oy = (H - k * (y1 - y0)) / 2;
  const X = (x) => ox + k * (x - x0), Y = (y) => H - oy - k * (y - y0);
  // grid: 1 m
  g.strokeStyle = "#eee"; g.lineWidth = 1;
  for (let gx = Math.ceil(x0); gx <= x1; gx++) { g.beginPath(); g.moveTo(X(gx), 0); g.lineTo(X(gx), H); g.stroke(); }
  for (let gy = Math.ceil(y0); gy <= y1; gy++) { g.beginPath(); g.moveTo(0, Y(gy)); g.lineTo(W, Y(gy)); g.stroke(); }
  const bodies = view.layout.bodies;
  bodies.forEach((b, i) => {
    g.strokeStyle = color(i); g.lineWidth = b.leader ? 2 : 1.5;
    g.setLineDash(b.leader ? [] : [6, 3]);
    g.beginPath();
    let pen = false;
    for (let j = 0; j <= upto; j++) {
      const p = s[j].p[i];
      if (p[0] === null) { pen = false; continue; }
      if (pen) g.lineTo(X(p[0]), Y(p[1])); else { g.moveTo(X(p[0]), Y(p[1])); pen = true; }
    }
    g.stroke();
  });
  g.setLineDash([]);
  const cur = s[upto];
  // virtual follower R_h (circle) and virtual leader R_v (cross) of every pair
  view.layout.pairs.forEach((pr, j) => {
    const v = cur.v[j];
    if (!v || v[0] === null) return;
    const i = bodies.findIndex((b) => b.name === pr.follower);
    g.strokeStyle = color(i); g.lineWidth = 1.5;
    g.beginPath(); g.arc(X(v[0]), Y(v[1]), 5, 0, 2 * Math.PI); g.stroke();
    const vx = X(v[2]), vy = Y(v[3]);
    g.beginPath(); g.moveTo(vx - 5, vy - 5); g.lineTo(vx + 5, vy + 5);
    g.moveTo(vx - 5, vy + 5); g.lineTo(vx + 5, vy - 5); g.stroke();
  });
  // current poses: a triangle pointing along the heading
  const drawn = [];
  bodies.forEach((b, i) => {
    const p = cur.p[i];
    if (p[0] === null) return;
    const px = X(p[0]), py = Y(p[1]), th = -p[2], r = 11;
    g.fillStyle = color(i);
    g.beginPath();
    g.moveTo(px + r * Math.cos(th), py + r * Math.sin(th));
    g.lineTo(px + 0.6 * r * Math.cos(th + 2.5), py + 0.6 * r * Math.sin(th + 2.5));
    g.lineTo(px + 0.6 * r * Math.cos(th - 2.5), py + 0.6 * r * Math.sin(th - 2.5));
    g.closePath(); g.fill();
    g.fillText(b.name, px + 12, py - 10);
    drawn.push({name: b.name, x: p[0], y: p[1], theta: p[2], px: px, py: py, color: color(i)});
  });
  g.fillStyle = "#444";
  g.fillText("x [m] \u2192, y [m] \u2191; grid 1 m; \u25cb virtual follower R_h, \u00d7 virtual leader R_v", 8, H - 6);
  return drawn;
}

function drawErrors(upto) {
  const cv = $("errors"), g = cv.getContext("2d");
  const W = cv.width, H = cv.height;
  g.clearRect(0, 0, W, H);
  const s = view.samples;
  if (!view.layout || upto < 0 || !view.layout.pairs.length) return;
  const t0 = s[0].t, t1 = Math.max(s[s.length - 1].t, t0 + 1e-9);
  const bodies = view.layout.bodies;
  ["rho_d - rho [m]", "phi_d - phi [rad]"].forEach((label, q) => {
    const top = q * H / 2 + 16, h = H / 2 - 36, left = 54, w = W - 64;
    let lo = 0, hi = 0;
    for (const smp of s) for (const e of smp.e) {
      if (e[q] !== null) { lo = Math.min(lo, e[q]); hi = Math.max(hi, e[q]); }
    }
    if (hi - lo < 1e-6) { hi += 1e-3; lo -= 1e-3; }
    const X = (t) => left + w * (t - t0) / (t1 - t0), Y = (e) => top + h * (hi - e) / (hi - lo);
    g.strokeStyle = "#999"; g.lineWidth = 1; g.strokeRect(left, top, w, h);
    g.beginPath(); g.moveTo(left, Y(0)); g.lineTo(left + w, Y(0)); g.stroke();
    g.fillStyle = "#222"; g.fillText(label, left, top - 4);
    g.fillText(fmt(hi, 3), 4, top + 8); g.fillText(fmt(lo, 3), 4, top + h);
    g.fillText(fmt(t0, 1, " s"), left, top + h + 12); g.fillText(fmt(t1, 1, " s"), left + w - 30, top + h + 12);
    view.layout.pairs.forEach((pr, j) => {
      const i = bodies.findIndex((b) => b.name === pr.follower);
      g.strokeStyle = color(i); g.lineWidth = 1.5; g.beginPath();
      let pen = false;
      for (let m = 0; m <= upto; m++) {
        const e = s[m].e[j][q];
        if (e === null) { pen = false; continue; }
        if (pen) g.lineTo(X(s[m].t), Y(e)); else { g.moveTo(X(s[m].t), Y(e)); pen = true; }
      }
      g.stroke();
    });
    if (view.mode === "replay") {
      g.strokeStyle = "#888"; g.setLineDash([3, 3]); g.beginPath();
      g.moveTo(X(s[upto].t), top); g.lineTo(X(s[upto].t), top + h); g.stroke(); g.setLineDash([]);
    }
  });
}

function drawStatus(upto) {
  const st = view.status || {};
  const cur = upto >= 0 ? view.samples[upto] : null;
  $("t").textContent = fmt(cur ? cur.t : st.t, 3, " s");
  $("wall").textContent = fmt(st.wall, 2, " s");
  $("rtf").textContent = fmt(st.rtf, 3) + (st.target ? " (target " + st.target + ")" : "");
  $("late").textContent = (st.late === undefined || st.late === null ? "-" : st.late)
    + (st.missed !== undefined && st.missed !== null ? " (went on at deadline " + st.missed + ")" : "");
  $("maxlate").textContent = fmt(st.max_lateness === null || st.max_lateness === undefined ? null : st.max_lateness * 1e3, 3, " ms");
  $("ended").textContent = st.ended ? "run ended" : "";
  // robots: live from the status, in replay the mode of the sample drawn
  const tbody = document.querySelector("#robots tbody");
  const rows = [];
  const names = view.layout ? view.layout.robots : [];
  names.forEach((name, r) => {
    const info = (st.robots || []).find((x) => x.name === name) || {};
    let mode = info.mode;
    if (view.mode === "replay" && cur && cur.m.length > r) mode = cur.m[r];
    let label = MODE_LABELS[mode] || "-";
    if (info.timeout) label += " (robot timeout)";
    const faults = info.faults ? Object.entries(info.faults).filter((kv) => kv[1]).map((kv) => kv[0] + " " + kv[1]).join(", ") : "";
    rows.push({name: name, mode: mode, label: label, fault_total: info.fault_total, faults: faults,
               silent: info.silent});
  });
  $("robots").style.display = rows.length ? "" : "none";
  tbody.innerHTML = "";
  for (const r of rows) {
    const tr = document.createElement("tr");
    tr.className = "mode-" + r.mode;
    tr.dataset.robot = r.name;
    tr.innerHTML = "<td></td><td class='label'></td><td></td><td></td>";
    tr.children[0].textContent = r.name;
    tr.children[1].textContent = r.label;
    tr.children[2].textContent = r.silent === undefined || r.silent === null ? "-" : fmt(r.silent, 3, " s ago");
    tr.children[3].textContent = (r.fault_total === undefined ? "-" : r.fault_total) + (r.faults ? " (" + r.faults + ")" : "");
    tbody.appendChild(tr);
  }
  view.robots = rows;
}

function draw() {
  const upto = view.mode === "replay" ? Number($("slider").value) : view.samples.length - 1;
  view.cursor = upto;
  view.drawn = drawPaths(upto);
  drawErrors(upto);
  drawStatus(upto);
  if (view.mode === "replay" && upto >= 0) $("slidertime").textContent = fmt(view.samples[upto].t, 3, " s");
  view.ready = view.layout !== null;
  view.frames = (view.frames || 0) + 1;
}

function legend() {
  const el = $("legend");
  el.innerHTML = "";
  view.layout.bodies.forEach((b, i) => {
    const span = document.createElement("span");
    span.innerHTML = "<span class='sw'></span>";
    span.firstChild.style.background = color(i);
    span.appendChild(document.createTextNode(b.name + (b.leader ? " (leader)" : "") + (b.robot ? " (robot)" : "")));
    el.appendChild(span);
  });
}

// -- messages --------------------------------------------------------------------------
function onMessage(msg) {
  view.messages += 1;
  if (msg.type === "init") {
    view.mode = msg.mode;
    view.layout = {bodies: msg.bodies, pairs: msg.pairs, robots: msg.robots};
    view.samples = msg.samples;
    view.status = msg.status || {};
    $("mode").textContent = msg.mode === "replay" ? "(replay of " + msg.folder + ")" : "(live)";
    legend();
    if (msg.mode === "replay") {
      $("replay").style.display = "block";
      const sl = $("slider");
      sl.max = String(Math.max(0, view.samples.length - 1));
      sl.value = sl.max;
      sl.oninput = schedule;
    }
  } else if (msg.type === "update") {
    for (const s of msg.samples) view.samples.push(s);
    view.status = msg.status;
  }
  schedule();
}

function connect() {
  const ws = new WebSocket("ws://" + location.host + "/ws");
  ws.onopen = () => { view.connected = true; $("conn").textContent = "connected"; $("conn").className = ""; };
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = () => {
    view.connected = false;
    $("conn").textContent = view.status && view.status.ended ? "run ended, server closed" : "disconnected";
    $("conn").className = "down";
  };
}
connect();
