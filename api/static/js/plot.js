// Convergence plot on a canvas: best feasible objective per generation (line and markers)
// over the population's fitness band q25-q75 and its median (dashed).

import { fmt } from "./util.js";

const COLORS = {
  bg: "#ffffff",
  axis: "#475467",
  grid: "#eaecf0",
  text: "#344054",
  best: "#2563eb",
  band: "rgba(249, 115, 22, 0.20)",
  bandEdge: "rgba(249, 115, 22, 0.55)",
  median: "rgba(194, 65, 12, 0.8)",
};

/** Round tick positions covering [lo, hi] (about n of them). */
export function niceTicks(lo, hi, n = 5, integer = false) {
  if (!(hi > lo)) {
    const d = Math.abs(lo) * 0.1 || 1;
    lo -= d;
    hi += d;
  }
  const raw = (hi - lo) / n;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const r = raw / mag;
  let step = (r >= 7.5 ? 10 : r >= 3.5 ? 5 : r >= 1.5 ? 2 : 1) * mag;
  if (integer) step = Math.max(1, Math.round(step));
  const first = Math.ceil(lo / step - 1e-9) * step;
  const ticks = [];
  for (let v = first; v <= hi + step * 1e-9 && ticks.length < 50; v += step) {
    ticks.push(Number(v.toPrecision(12)));
  }
  return { ticks, step };
}

function finite(v) {
  return typeof v === "number" && Number.isFinite(v);
}

/** Runs of consecutive indices where pick(h) is finite: [[i0, i1, ...], ...]. */
function runs(history, pick) {
  const out = [];
  let cur = [];
  history.forEach((h, i) => {
    if (finite(pick(h))) cur.push(i);
    else if (cur.length) {
      out.push(cur);
      cur = [];
    }
  });
  if (cur.length) out.push(cur);
  return out;
}

function setup(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth;
  const h = canvas.clientHeight;
  if (!w || !h) return null;
  const W = Math.round(w * dpr);
  const H = Math.round(h * dpr);
  if (canvas.width !== W || canvas.height !== H) {
    canvas.width = W;
    canvas.height = H;
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, w, h };
}

/**
 * Draw the history (GenerationRecord dicts) on the canvas; sets data-points to the number
 * of generations drawn. unit labels the y axis.
 */
export function drawPlot(canvas, history, { unit = "" } = {}) {
  const s = setup(canvas);
  if (!s) return false;
  const { ctx, w, h } = s;
  ctx.fillStyle = COLORS.bg;
  ctx.fillRect(0, 0, w, h);
  ctx.font = "12px system-ui, sans-serif";
  const m = { l: 66, r: 14, t: 30, b: 42 };
  const legend = layoutLegend(ctx, m.l + 4, w - m.r);
  m.t = legend.height + 14;
  const pw = w - m.l - m.r;
  const ph = h - m.t - m.b;

  const ys = [];
  for (const r of history) {
    for (const v of [r.best_objective, r.fitness_q25, r.fitness_q75]) if (finite(v)) ys.push(v);
  }
  const gens = history.map((r, i) => (finite(r.generation) ? r.generation : i));
  let x0 = gens.length ? Math.min(...gens) : 0;
  let x1 = gens.length ? Math.max(...gens) : 1;
  if (x1 - x0 < 1) x1 = x0 + 1;
  let y0 = ys.length ? Math.min(...ys) : 0;
  let y1 = ys.length ? Math.max(...ys) : 1;
  if (!(y1 > y0)) {
    const d = Math.abs(y0) * 0.05 || 1;
    y0 -= d;
    y1 += d;
  }
  const pad = (y1 - y0) * 0.06;
  y0 -= pad;
  y1 += pad;
  const yt = niceTicks(y0, y1, Math.max(3, Math.round(ph / 50)));
  const xt = niceTicks(x0, x1, Math.max(2, Math.min(10, Math.round(pw / 70))), true);
  const X = (g) => m.l + ((g - x0) / (x1 - x0)) * pw;
  const Y = (v) => m.t + (1 - (v - y0) / (y1 - y0)) * ph;

  // grid and tick labels
  ctx.strokeStyle = COLORS.grid;
  ctx.lineWidth = 1;
  ctx.fillStyle = COLORS.text;
  ctx.textAlign = "right";
  ctx.textBaseline = "middle";
  for (const v of yt.ticks) {
    if (v < y0 || v > y1) continue;
    const y = Math.round(Y(v)) + 0.5;
    ctx.beginPath();
    ctx.moveTo(m.l, y);
    ctx.lineTo(m.l + pw, y);
    ctx.stroke();
    ctx.fillText(fmt(v), m.l - 6, y);
  }
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  for (const g of xt.ticks) {
    if (g < x0 || g > x1) continue;
    const x = Math.round(X(g)) + 0.5;
    ctx.beginPath();
    ctx.moveTo(x, m.t);
    ctx.lineTo(x, m.t + ph);
    ctx.stroke();
    ctx.fillText(String(g), x, m.t + ph + 5);
  }
  // axes
  ctx.strokeStyle = COLORS.axis;
  ctx.beginPath();
  ctx.moveTo(m.l + 0.5, m.t);
  ctx.lineTo(m.l + 0.5, m.t + ph + 0.5);
  ctx.lineTo(m.l + pw, m.t + ph + 0.5);
  ctx.stroke();
  ctx.fillStyle = COLORS.text;
  ctx.fillText("generation", m.l + pw / 2, h - 16);
  ctx.save();
  ctx.translate(14, m.t + ph / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.textBaseline = "middle";
  ctx.fillText(unit ? `objective (${unit})` : "objective", 0, 0);
  ctx.restore();

  if (!history.length) {
    ctx.fillStyle = "#98a2b3";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    ctx.fillText("waiting for the first generation…", m.l + pw / 2, m.t + ph / 2);
    canvas.dataset.points = "0";
    return true;
  }

  ctx.save();
  ctx.beginPath();
  ctx.rect(m.l, m.t, pw, ph);
  ctx.clip();
  // fitness band q25..q75
  for (const run of runs(history, (r) => (finite(r.fitness_q75) ? r.fitness_q25 : NaN))) {
    ctx.beginPath();
    run.forEach((i, k) => {
      const p = [X(gens[i]), Y(history[i].fitness_q75)];
      if (k === 0) ctx.moveTo(...p);
      else ctx.lineTo(...p);
    });
    for (let k = run.length - 1; k >= 0; k--) {
      const i = run[k];
      ctx.lineTo(X(gens[i]), Y(history[i].fitness_q25));
    }
    ctx.closePath();
    ctx.fillStyle = COLORS.band;
    ctx.fill();
    ctx.strokeStyle = COLORS.bandEdge;
    ctx.lineWidth = 1;
    ctx.stroke();
    if (run.length === 1) {
      // a band of one generation: a vertical bar
      const i = run[0];
      ctx.lineWidth = 6;
      ctx.beginPath();
      ctx.moveTo(X(gens[i]), Y(history[i].fitness_q25));
      ctx.lineTo(X(gens[i]), Y(history[i].fitness_q75));
      ctx.strokeStyle = COLORS.band;
      ctx.stroke();
    }
  }
  // median
  ctx.setLineDash([4, 3]);
  ctx.strokeStyle = COLORS.median;
  ctx.lineWidth = 1;
  for (const run of runs(history, (r) => r.fitness_median)) {
    ctx.beginPath();
    run.forEach((i, k) => {
      const p = [X(gens[i]), Y(history[i].fitness_median)];
      if (k === 0) ctx.moveTo(...p);
      else ctx.lineTo(...p);
    });
    ctx.stroke();
  }
  ctx.setLineDash([]);
  // best feasible objective
  ctx.strokeStyle = COLORS.best;
  ctx.fillStyle = COLORS.best;
  ctx.lineWidth = 2;
  for (const run of runs(history, (r) => r.best_objective)) {
    ctx.beginPath();
    run.forEach((i, k) => {
      const p = [X(gens[i]), Y(history[i].best_objective)];
      if (k === 0) ctx.moveTo(...p);
      else ctx.lineTo(...p);
    });
    ctx.stroke();
    ctx.beginPath();
    for (const i of run) {
      const x = X(gens[i]);
      const y = Y(history[i].best_objective);
      ctx.moveTo(x + 3, y);
      ctx.arc(x, y, 3, 0, 2 * Math.PI);
    }
    ctx.fill();
  }
  ctx.restore();

  drawLegend(ctx, legend.items);
  canvas.dataset.points = String(history.length);
  return true;
}

const LEGEND = [
  ["line", "best feasible"],
  ["band", "population fitness q25–q75"],
  ["dash", "median"],
];

/** Legend items placed left to right, wrapping onto more rows when the canvas is narrow. */
function layoutLegend(ctx, x0, x1) {
  const items = [];
  let x = x0;
  let y = 14;
  for (const [kind, label] of LEGEND) {
    const width = 23 + ctx.measureText(label).width;
    if (x > x0 && x + width > x1) {
      x = x0;
      y += 17;
    }
    items.push({ kind, label, x, y });
    x += width + 16;
  }
  return { items, height: y + 6 };
}

function drawLegend(ctx, items) {
  ctx.textAlign = "left";
  ctx.textBaseline = "middle";
  for (const { kind, label, x, y } of items) {
    if (kind === "band") {
      ctx.fillStyle = COLORS.band;
      ctx.fillRect(x, y - 5, 18, 10);
    } else {
      ctx.strokeStyle = kind === "line" ? COLORS.best : COLORS.median;
      ctx.lineWidth = kind === "line" ? 2 : 1;
      ctx.setLineDash(kind === "dash" ? [4, 3] : []);
      ctx.beginPath();
      ctx.moveTo(x, y);
      ctx.lineTo(x + 18, y);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    ctx.fillStyle = COLORS.text;
    ctx.fillText(label, x + 23, y);
  }
}
