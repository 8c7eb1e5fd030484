// What both pages share: the page's token, the helpers that put text into the page (with
// textContent, never as HTML), the heat colour of the tables and the arena drawing: the
// world's boundary, obstacles and walls, the path the robot took and its pose, scaled to fit
// the canvas.
"use strict";

const token = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);

function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) e.textContent = String(text);
  if (cls) e.className = cls;
  return e;
}

function heat(v, lo, hi) {
  if (!(hi > lo)) return "#ffffff";
  const t = (v - lo) / (hi - lo);
  // White to blue as the value rises; the lowest values light red.
  const r = Math.round(255 - 180 * t), g = Math.round(255 - 120 * t);
  return t < 0.02 ? "#fbe9e7" : `rgb(${r},${g},255)`;
}

// `v` holds `world`, `path` and `last` as the frames carry them; `style` is the page's
// padding and line widths (the run's page is larger than a fleet's tile).
function drawArena(c, v, style) {
  const ctx = c.getContext("2d");
  const w = v.world;
  ctx.clearRect(0, 0, c.width, c.height);
  if (!w) return;
  const xs = w.boundary.map((p) => p[0]), ys = w.boundary.map((p) => p[1]);
  const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  const pad = style.pad;
  const k = Math.min((c.width - 2 * pad) / (x1 - x0 || 1), (c.height - 2 * pad) / (y1 - y0 || 1));
  const X = (x) => pad + (x - x0) * k, Y = (y) => c.height - pad - (y - y0) * k;
  const poly = (pts, close) => {
    ctx.beginPath();
    pts.forEach((p, i) => (i ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
    if (close) ctx.closePath();
  };
  ctx.lineWidth = style.wall; ctx.strokeStyle = "#333"; ctx.fillStyle = "#fff";
  poly(w.boundary, true); ctx.fill(); ctx.stroke();
  ctx.fillStyle = "#999";
  w.obstacles.forEach((o) => { poly(o, true); ctx.fill(); ctx.stroke(); });
  w.walls.forEach((o) => { poly(o, false); ctx.stroke(); });
  const path = v.path || [];
  if (path.length > 1) {
    ctx.lineWidth = style.path; ctx.strokeStyle = "rgba(31,111,178,0.6)";
    poly(path, false); ctx.stroke();
  }
  const pose = v.last && v.last.pose;
  if (pose) {
    const [x, y, h] = pose;
    ctx.fillStyle = v.last.left_bumper || v.last.right_bumper ? "#e53935" : "#1f6fb2";
    ctx.beginPath(); ctx.arc(X(x), Y(y), 7 * k, 0, 2 * Math.PI); ctx.fill();
    ctx.strokeStyle = "#fff"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(X(x), Y(y));
    ctx.lineTo(X(x + 9 * Math.cos(h)), Y(y + 9 * Math.sin(h))); ctx.stroke();
  }
}
