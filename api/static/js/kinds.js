// The job view's parts for the two other kinds of job: a joint-count range (one row per
// count, each its own job) and a front (its non-dominated designs as a table and a scatter).

import { fmt, pct, setText } from "./util.js";

const SVG = "http://www.w3.org/2000/svg";

function cell(tr, text, cls = "") {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  tr.append(td);
  return td;
}

/** A range job's counts (JobPublic.counts) in tbody; best: the summary's overall best
 * count (marked), or null; onOpen(id) opens a count's job. */
export function renderCounts(tbody, counts, unit, best, onOpen) {
  const key = JSON.stringify([counts, best]);
  if (tbody.dataset.key === key) return;
  tbody.dataset.key = key;
  tbody.replaceChildren(
    ...counts.map((c) => {
      const tr = document.createElement("tr");
      tr.dataset.joints = String(c.joints);
      if (best === c.joints) tr.classList.add("selected");
      cell(tr, best === c.joints ? `${c.joints} ★` : String(c.joints), "num");
      cell(tr, c.state ?? "expired");
      cell(tr, c.best ? `${fmt(c.best.objective)}${unit ? ` ${unit}` : ""}` : "–", "num");
      cell(tr, c.best ? pct(c.best.reachability) : "–", "num");
      const td = cell(tr, "");
      const btn = document.createElement("button");
      btn.type = "button";
      btn.className = "secondary small open-count";
      btn.textContent = `open ${c.id.slice(0, 8)}`;
      btn.title = c.id;
      btn.addEventListener("click", () => onOpen(c.id));
      td.append(btn);
      return tr;
    }),
  );
}

function svgEl(name, attrs, text) {
  const el = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
  if (text !== undefined) el.textContent = text;
  return el;
}

/** A front result (result.front, result.objectives) as a table and an SVG scatter of its
 * first two objectives, its knee (result.knee) ringed; onPick(point) when a row or a point
 * is clicked. Returns pick(i), which selects point i as a click does. */
export function renderFront(svg, table, result, onPick) {
  const objs = result.objectives;
  const pts = result.front;
  const head = table.querySelector("thead tr");
  head.replaceChildren(
    ...["#", ...objs.map((o) => `${o.name} (${o.unit}, ${o.sense})`), "reachability", "lengths (cm)"].map(
      (t) => Object.assign(document.createElement("th"), { textContent: t }),
    ),
  );
  const tbody = table.querySelector("tbody");
  const rows = pts.map((p, i) => {
    const tr = document.createElement("tr");
    tr.dataset.index = String(i);
    cell(tr, String(i + 1), "num");
    for (const o of objs) cell(tr, fmt(p.objectives[o.name], 5), "num");
    cell(tr, pct(p.reachability), "num");
    cell(tr, p.x.map((v) => fmt(v, 4)).join(", "));
    tr.addEventListener("click", () => pick(i));
    return tr;
  });
  tbody.replaceChildren(...rows);

  const W = 560, H = 320, L = 64, R = 16, T = 16, B = 44; // prettier-ignore
  const [a, b] = objs;
  const xs = pts.map((p) => p.objectives[a.name]);
  const ys = pts.map((p) => p.objectives[b.name]);
  const span = (v) => {
    const lo = Math.min(...v), hi = Math.max(...v);
    const pad = hi > lo ? 0.06 * (hi - lo) : Math.abs(lo) * 0.05 || 1;
    return [lo - pad, hi + pad];
  };
  const [x0, x1] = pts.length ? span(xs) : [0, 1];
  const [y0, y1] = pts.length ? span(ys) : [0, 1];
  const sx = (v) => L + ((v - x0) / (x1 - x0)) * (W - L - R);
  const sy = (v) => H - B - ((v - y0) / (y1 - y0)) * (H - T - B);
  const parts = [
    svgEl("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "none", stroke: "#999" }),
    svgEl("text", { x: (L + W - R) / 2, y: H - 8, "text-anchor": "middle", "font-size": 12 },
      `${a.name} (${a.unit})`), // prettier-ignore
    svgEl("text", { x: 14, y: (T + H - B) / 2, "text-anchor": "middle", "font-size": 12,
      transform: `rotate(-90 14 ${(T + H - B) / 2})` }, `${b.name} (${b.unit})`), // prettier-ignore
  ];
  for (const [v, x] of [[x0, L], [x1, W - R]]) {
    parts.push(svgEl("text", { x, y: H - B + 16, "text-anchor": "middle", "font-size": 11 }, fmt(v)));
  }
  for (const [v, y] of [[y0, H - B], [y1, T + 10]]) {
    parts.push(svgEl("text", { x: L - 6, y, "text-anchor": "end", "font-size": 11 }, fmt(v)));
  }
  const order = pts.map((_, i) => i).sort((i, j) => xs[i] - xs[j]);
  if (order.length > 1) {
    const d = order.map((i, k) => `${k ? "L" : "M"}${sx(xs[i]).toFixed(1)},${sy(ys[i]).toFixed(1)}`);
    parts.push(svgEl("path", { d: d.join(" "), fill: "none", stroke: "#8ab", "stroke-width": 1 }));
  }
  const dots = pts.map((p, i) => {
    const c = svgEl("circle", { cx: sx(xs[i]).toFixed(1), cy: sy(ys[i]).toFixed(1), r: 5,
      fill: "#2a6fdb", stroke: "#fff", "data-index": i, class: "front-point" }); // prettier-ignore
    c.append(svgEl("title", {}, `${a.name} ${fmt(xs[i])}, ${b.name} ${fmt(ys[i])}`));
    c.addEventListener("click", () => pick(i));
    return c;
  });
  const k = result.knee;
  if (k != null && pts[k]) {
    const ring = svgEl("circle", { cx: sx(xs[k]).toFixed(1), cy: sy(ys[k]).toFixed(1), r: 9,
      fill: "none", stroke: "#e07b00", "stroke-width": 2, class: "front-knee" }); // prettier-ignore
    ring.append(svgEl("title", {}, `the knee: point ${k + 1}, nearest the ideal`));
    parts.push(ring);
  }
  svg.replaceChildren(...parts, ...dots);
  svg.dataset.points = String(pts.length);

  function pick(i) {
    rows.forEach((tr, k) => tr.classList.toggle("selected", k === i));
    dots.forEach((c, k) => c.setAttribute("fill", k === i ? "#e07b00" : "#2a6fdb"));
    onPick(pts[i]);
  }
  return pick;
}

/** The design view of front point pt: the result's shared view with the point's own mask,
 * poses and reachability (core.run.front.point_view). */
export function pointView(result, pt) {
  return { ...result.view, reached: pt.reached, poses: pt.poses, reachability: pt.reachability };
}

/** The note over a front: its size so far and what it trades. */
export function frontNote(el, job) {
  const n = job.front_size ?? 0;
  const what = (job.objectives || []).join(" vs ");
  const hv = job.hypervolume == null ? "" : ` · hypervolume ${fmt(job.hypervolume, 5)}`;
  setText(el, `${n} non-dominated feasible design${n === 1 ? "" : "s"} · ${what} · reachability ≥ ${fmt(job.alpha)} %${hv}`);
}
