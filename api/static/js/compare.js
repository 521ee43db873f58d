// Succeeded runs side by side (GET /v1/compare): the table crdesign compare prints and the
// runs' convergence curves on one SVG plot.

import { fmt, setText } from "./util.js";

const SVG = "http://www.w3.org/2000/svg";
const COLOURS = ["#2a6fdb", "#e07b00", "#2e9d55", "#c23b3b", "#7b52c7", "#8a6d3b", "#d048a0", "#4a9bb0"];

function svgEl(name, attrs, text) {
  const el = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
  if (text !== undefined) el.textContent = text;
  return el;
}

function value(v) {
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : fmt(v, 6);
  if (v === null || v === undefined) return "–";
  return typeof v === "object" ? JSON.stringify(v) : String(v);
}

/** The comparison body in table (one column per job, coloured as its curve) and the curves
 * (best objective per generation) in svg. */
export function renderCompare(svg, table, body) {
  const head = table.querySelector("thead tr");
  head.replaceChildren(
    Object.assign(document.createElement("th"), { textContent: "" }),
    ...body.runs.map((id, i) => {
      const th = Object.assign(document.createElement("th"), { textContent: id.slice(0, 8), title: id });
      th.style.color = COLOURS[i % COLOURS.length];
      return th;
    }),
  );
  table.querySelector("tbody").replaceChildren(
    ...body.rows.map(([label, ...values]) => {
      const tr = document.createElement("tr");
      tr.dataset.row = label;
      if (body.differ.includes(label)) tr.classList.add("differ");
      tr.append(Object.assign(document.createElement("th"), { textContent: label }));
      for (const v of values) tr.append(Object.assign(document.createElement("td"), { textContent: value(v), className: "num" }));
      return tr;
    }),
  );

  const W = 560, H = 280, L = 64, R = 16, T = 16, B = 40; // prettier-ignore
  const curves = body.runs.map((id) => (body.curves[id] || []).filter(([, y]) => y !== null));
  const all = curves.flat();
  const gx = all.map(([g]) => g), ys = all.map(([, y]) => y); // prettier-ignore
  const x0 = 0, x1 = Math.max(1, ...gx); // prettier-ignore
  let y0 = Math.min(...ys), y1 = Math.max(...ys); // prettier-ignore
  if (!all.length) [y0, y1] = [0, 1];
  if (y1 === y0) [y0, y1] = [y0 - 1, y1 + 1];
  const sx = (v) => L + ((v - x0) / (x1 - x0)) * (W - L - R);
  const sy = (v) => H - B - ((v - y0) / (y1 - y0)) * (H - T - B);
  const parts = [
    svgEl("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "none", stroke: "#999" }),
    svgEl("text", { x: (L + W - R) / 2, y: H - 6, "text-anchor": "middle", "font-size": 12 }, "generation"),
    svgEl("text", { x: 14, y: (T + H - B) / 2, "text-anchor": "middle", "font-size": 12,
      transform: `rotate(-90 14 ${(T + H - B) / 2})` }, "best objective"), // prettier-ignore
    svgEl("text", { x: L, y: H - B + 16, "text-anchor": "middle", "font-size": 11 }, String(x0)),
    svgEl("text", { x: W - R, y: H - B + 16, "text-anchor": "middle", "font-size": 11 }, String(x1)),
    svgEl("text", { x: L - 6, y: H - B, "text-anchor": "end", "font-size": 11 }, fmt(y0)),
    svgEl("text", { x: L - 6, y: T + 10, "text-anchor": "end", "font-size": 11 }, fmt(y1)),
  ];
  const lines = curves.map((pts, i) => {
    const d = pts.map(([g, y], k) => `${k ? "L" : "M"}${sx(g).toFixed(1)},${sy(y).toFixed(1)}`).join(" ");
    const path = svgEl("path", { d: d || "M0,0", fill: "none", stroke: COLOURS[i % COLOURS.length],
      "stroke-width": 2, class: "compare-curve", "data-job": body.runs[i], "data-points": pts.length }); // prettier-ignore
    path.append(svgEl("title", {}, body.runs[i]));
    return path;
  });
  svg.replaceChildren(...parts, ...lines);
  svg.dataset.lines = String(lines.length);
}

/** The note over the comparison: how many jobs and which settings differ. */
export function compareNote(el, body) {
  const differ = body.differ.length ? `settings that differ: ${body.differ.join(", ")}` : "same settings";
  setText(el, `${body.runs.length} jobs · ${differ}`);
}
