// Small helpers shared by the page's modules.

export const $ = (sel, root = document) => root.querySelector(sel);
export const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));

/** A number for display: about 4 significant digits, "–" for none. */
export function fmt(v, digits = 4) {
  if (v === null || v === undefined || typeof v !== "number" || Number.isNaN(v)) return "–";
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "−∞";
  const a = Math.abs(v);
  if (a !== 0 && (a >= 1e6 || a < 1e-3)) return v.toExponential(2);
  if (a >= 10 ** digits) return String(Math.round(v));
  return String(Number(v.toPrecision(digits)));
}

export function pct(fraction) {
  if (typeof fraction !== "number" || !Number.isFinite(fraction)) return "–";
  return `${(100 * fraction).toFixed(1)} %`;
}

export function setText(el, text) {
  const t = String(text);
  if (el.textContent !== t) el.textContent = t;
}

export const sleep = (ms, signal) =>
  new Promise((resolve) => {
    const t = setTimeout(resolve, ms);
    signal?.addEventListener("abort", () => {
      clearTimeout(t);
      resolve();
    });
  });

function csvCell(v) {
  if (v === null || v === undefined) return "";
  const s = String(v);
  return /[",\n]/.test(s) ? `"${s.replace(/"/g, '""')}"` : s;
}

/** history.csv as core.run.report writes it: one row per generation, best_<name> columns. */
export function historyCsv(history, names) {
  const n = names.length || Math.max(0, ...history.map((h) => (h.best_x ? h.best_x.length : 0)));
  const cols = names.length ? names : Array.from({ length: n }, (_, i) => `x${i + 1}`);
  const head = [
    "generation", "best_objective", "best_reachability", "fitness_min", "fitness_q25",
    "fitness_median", "fitness_q75", "fitness_max", "n_feasible", "eval_seconds",
    ...cols.map((c) => `best_${c}`),
  ];
  const rows = [head.join(",")];
  for (const h of history) {
    const best = h.best_x ? h.best_x : cols.map(() => null);
    const secs = typeof h.eval_seconds === "number" ? Number(h.eval_seconds.toFixed(4)) : null;
    rows.push(
      [
        h.generation, h.best_objective, h.best_reachability, h.fitness_min, h.fitness_q25,
        h.fitness_median, h.fitness_q75, h.fitness_max, h.n_feasible, secs, ...best,
      ]
        .map(csvCell)
        .join(","),
    );
  }
  return `${rows.join("\r\n")}\r\n`;
}

/** Offer text as a file download. */
export function download(filename, text, type) {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = document.createElement("a");
  a.href = url;
  a.download = filename;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}

/** A table cell with a × button that removes row tr, then calls after(). */
export function removeCell(tr, title, after) {
  const td = document.createElement("td");
  const btn = document.createElement("button");
  btn.type = "button";
  btn.className = "secondary small";
  btn.textContent = "×";
  btn.title = title;
  btn.addEventListener("click", () => {
    tr.remove();
    after();
  });
  td.append(btn);
  return td;
}
