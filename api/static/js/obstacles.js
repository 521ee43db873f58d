// The obstacles table of the new-job form: boxes (two corners, cm) and meshes from a file
// uploaded to the service (POST /v1/workspaces, the workspace's own endpoint), each file
// placed by its own units, scale, rotation and move as the workspace's part is, and drawn in
// the preview from the service's placed triangles (POST /v1/workspaces/{id}/preview, mesh).

import { api, ApiError, detailMessage, meta } from "./api.js";
import { $, $$, fmt, removeCell } from "./util.js";

// a box obstacle's corners, as its table row's inputs hold them
const CORNERS = ["min", "max"];
// an obstacle's upload is read as surface targets at the sparsest spacing: its targets are
// never used, and so any closed mesh reads (a thin plate has no voxel inside)
const SURFACE = { spacing: 100 };
const PLACE_DELAY_MS = 300; // a file obstacle is placed anew this long after the last edit
// two triangles per face of the cube whose corners are numbered by their bits
const QUADS = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];
const CUBE_FACES = QUADS.flatMap(([a, b, c, d]) => [[a, b, c], [a, c, d]]);

export class ObstacleTable {
  /** form: the JobForm (its errors, its preview's redraw). */
  constructor(form) {
    this.form = form;
    this.root = form.root;
    this.body = $("#obstacles-table tbody", this.root);
    this.picker = $("#obstacle-file", this.root);
    this.files = new Map(); // a file row -> {file, id, mesh, busy, timer, seq, refused}
    this.picker.accept = [...meta.workspace.suffixes.filter((s) => s !== ".csv"), "application/octet-stream"].join(",");
    $("#add-obstacle", this.root).addEventListener("click", () => {
      this.addBox({ box: { min: ["", "", ""], max: ["", "", ""] } });
      this.renumber();
    });
    $("#add-obstacle-file", this.root).addEventListener("click", () => this.picker.click());
    this.picker.addEventListener("change", () => {
      const f = this.picker.files[0];
      this.picker.value = ""; // the same file may be chosen again for another obstacle
      if (!f) return;
      const tr = this.addFile(f);
      this.renumber();
      this._upload(tr);
    });
    const edited = (t) => {
      const tr = t.closest?.("#obstacles-table tbody tr");
      if (tr && this.files.has(tr) && t.dataset.part !== "label") this._schedulePlace(tr);
    };
    this.body.addEventListener("input", (e) => edited(e.target));
    this.body.addEventListener("change", (e) => {
      if (e.target.tagName === "SELECT") edited(e.target);
    });
  }

  /** The table filled from a spec's obstacles: its boxes (the others are kept by the form
   * as they are). */
  fill(obstacles) {
    this.body.replaceChildren();
    for (const st of this.files.values()) clearTimeout(st.timer);
    this.files.clear();
    for (const o of obstacles || []) if (o.box) this.addBox(o);
    this.renumber();
  }

  _row(kind, label, placeholder) {
    const tr = document.createElement("tr");
    tr.dataset.kind = kind;
    const td = document.createElement("td");
    td.append(input("text", "label", label ?? "", placeholder));
    const err = document.createElement("div");
    err.className = "err";
    td.append(err);
    tr.append(td);
    return tr;
  }

  addBox(o) {
    const tr = this._row("box", o.label, "label");
    for (const corner of CORNERS) {
      // a grid inside the cell: a cell that is itself a grid leaves the table's row
      const td = document.createElement("td");
      td.append(vec3(corner, o.box[corner] || []));
      tr.append(td);
    }
    this._finish(tr);
    return tr;
  }

  /** A row for an obstacle from file f, placed by its own inputs (read when uploaded). */
  addFile(f) {
    const tr = this._row("file", "", f.name);
    const status = document.createElement("div");
    status.className = "info";
    status.dataset.part = "status";
    status.textContent = `uploading ${f.name}…`;
    tr.firstChild.insertBefore(status, tr.firstChild.querySelector(".err"));
    const unitsCell = document.createElement("td");
    const units = document.createElement("select");
    units.dataset.part = "units";
    units.title = "the file's units";
    const ws = meta.workspace;
    units.append(new Option(`${ws.default_units} (a ${ws.formats.step} file: its own)`, ""));
    for (const u of ws.units) units.append(new Option(u, u));
    const scale = input("number", "scale", "1");
    scale.title = "scale";
    unitsCell.append(labelled("units", units), labelled("scale", scale));
    const placeCell = document.createElement("td");
    placeCell.append(
      labelled("rotate (°)", vec3("rotation", [0, 0, 0])),
      labelled("move (cm)", vec3("translation", [0, 0, 0])),
    );
    tr.append(unitsCell, placeCell);
    this.files.set(tr, { file: f, id: null, mesh: null, busy: null, timer: null, seq: 0 });
    this._finish(tr);
    return tr;
  }

  _finish(tr) {
    tr.append(removeCell(tr, "remove this obstacle", () => {
      const st = this.files.get(tr);
      if (st) clearTimeout(st.timer);
      this.files.delete(tr);
      this.renumber();
      this.form._schedulePreview();
      this.form.redraw();
    }));
    this.body.append(tr);
  }

  renumber() {
    $$("tr", this.body).forEach((tr, i) => {
      tr.dataset.obstacle = String(i);
      for (const el of tr.querySelectorAll("input, select")) el.id = `obstacle-${i}-${el.dataset.part}`;
      tr.querySelector(".err").dataset.errorFor = `obstacles.${i}`;
    });
  }

  _key(tr) {
    return `obstacles.${tr.dataset.obstacle}`;
  }

  _status(tr, text, state) {
    const el = tr.querySelector('[data-part="status"]');
    el.textContent = text;
    el.classList.toggle("ok", state === "placed");
    tr.dataset.state = state;
  }

  /** A file row's placement block {units?, scale, rotation, translation}, or null when a
   * field holds no number (an empty one is its default). */
  placement(tr) {
    const num = (part, empty) => {
      const el = tr.querySelector(`[data-part="${part}"]`);
      if (el.validity?.badInput) return NaN;
      const raw = el.value.trim();
      return raw === "" ? empty : Number(raw);
    };
    const out = { scale: num("scale", 1) };
    const units = tr.querySelector('[data-part="units"]').value;
    if (units) out.units = units;
    out.rotation = [0, 1, 2].map((k) => num(`rotation-${k}`, 0));
    out.translation = [0, 1, 2].map((k) => num(`translation-${k}`, 0));
    const values = [out.scale, ...out.rotation, ...out.translation];
    return values.every(Number.isFinite) ? out : null;
  }

  async _upload(tr) {
    const st = this.files.get(tr);
    const form = new FormData();
    form.append("file", st.file, st.file.name);
    form.append("surface", JSON.stringify(SURFACE));
    st.busy = (async () => {
      try {
        const ws = await api("/v1/workspaces", { method: "POST", form });
        if (!this.files.has(tr)) return;
        st.id = ws.id;
        st.read = ws;
        await this._place(tr);
      } catch (err) {
        if (!this.files.has(tr)) return;
        st.id = null;
        st.refused = message(err);
        // the row stays, with what was typed in it: remove it, then add another file
        this._status(tr, `${st.file.name} was refused`, "refused");
        this.form._setError(this._key(tr), `${st.file.name}: ${st.refused}`);
      }
    })();
    await st.busy;
  }

  _schedulePlace(tr) {
    const st = this.files.get(tr);
    if (!st.id) return; // not read: the placement waits for the file
    clearTimeout(st.timer);
    st.timer = setTimeout(() => {
      st.timer = null;
      if (this.files.has(tr)) st.busy = this._place(tr);
    }, PLACE_DELAY_MS);
  }

  /** The uploaded file placed as the row says: its triangles for the preview. */
  async _place(tr) {
    const st = this.files.get(tr);
    const key = this._key(tr);
    this.form._clearError(key);
    const placement = this.placement(tr);
    if (!placement) {
      st.mesh = null;
      this._status(tr, "not placed", "error");
      this.form._setError(key, "scale, rotate and move take numbers");
      this.form.redraw();
      return;
    }
    const seq = ++st.seq;
    this._status(tr, `placing ${st.file.name}…`, "placing");
    try {
      const body = { ...placement, surface: SURFACE, mesh: true, points: 0 };
      const ws = await api(`/v1/workspaces/${encodeURIComponent(st.id)}/preview`, {
        method: "POST",
        json: body,
      });
      if (seq !== st.seq || !this.files.has(tr)) return;
      st.mesh = ws.mesh;
      const [lo, hi] = bounds(ws.mesh?.vertices || []);
      const v = (p) => `[${p.map((x) => fmt(x)).join(", ")}]`;
      const unit = ws.stated_units ? `${ws.stated_units} (stated by the file)` : ws.units;
      this._status(
        tr,
        `${ws.format.toUpperCase()} in ${unit}` + (lo ? ` · ${v(lo)} – ${v(hi)} cm` : ""),
        "placed",
      );
      if (lo) tr.dataset.bounds = JSON.stringify([lo, hi]);
      for (const w of ws.warnings || []) this.form._setError(key, w);
    } catch (err) {
      if (seq !== st.seq) return;
      st.mesh = null;
      delete tr.dataset.bounds;
      this._status(tr, "not placed: fix the marked field", "error");
      this.form._setError(key, message(err));
    }
    this.form.redraw();
  }

  /** Resolves when every upload and placement under way has answered. */
  async settled() {
    for (const [tr, st] of this.files) {
      if (st.timer) {
        clearTimeout(st.timer);
        st.timer = null;
        st.busy = this._place(tr);
      }
    }
    await Promise.all([...this.files.values()].map((st) => st.busy));
  }

  /** The table's obstacles as a problem's [{box: {min, max}} | {id, units?, scale, rotation,
   * translation}, with label?]; a field that cannot be read is pushed onto errors as a
   * [key, message] pair. num(input, options) reads a number as the form does. */
  read(errors, num) {
    return $$("tr", this.body).map((tr, i) => {
      const label = tr.querySelector('[data-part="label"]').value.trim();
      const st = this.files.get(tr);
      let o;
      if (st) {
        const placement = this.placement(tr);
        if (!st.id) {
          const why = st.refused ? ` (${st.refused})` : "";
          errors.push([this._key(tr), `obstacle ${i + 1}: ${st.file.name} was not accepted${why}: ` +
            "remove it, then add another file"]);
        } else if (!placement) {
          errors.push([this._key(tr), `obstacle ${i + 1}: scale, rotate and move take numbers`]);
        }
        o = { id: st.id ?? "", ...placement };
      } else {
        const box = {};
        for (const corner of CORNERS) {
          box[corner] = [0, 1, 2].map((k) =>
            num(tr.querySelector(`[data-part="${corner}-${k}"]`), { required: true, key: "obstacles" }),
          );
          if (box[corner].some((v) => v === null)) {
            errors.push(["obstacles", `obstacle ${i + 1}: give all six corner numbers`]);
          }
        }
        o = { box };
      }
      return label ? { ...o, label } : o;
    });
  }

  /** The obstacles to draw, as meshes {vertices, faces}: the readable boxes and the
   * placed files (the others are left out; Submit names them). */
  meshes() {
    const out = [];
    for (const tr of $$("tr", this.body)) {
      const st = this.files.get(tr);
      if (st) {
        if (st.mesh) out.push(st.mesh);
        continue;
      }
      const read = (corner) =>
        [0, 1, 2].map((k) => Number(tr.querySelector(`[data-part="${corner}-${k}"]`).value));
      const lo = read("min");
      const hi = read("max");
      if (![...lo, ...hi].every(Number.isFinite)) continue;
      const vertices = [];
      for (let i = 0; i < 8; i++) {
        vertices.push([i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]]);
      }
      out.push({ vertices, faces: CUBE_FACES });
    }
    return out;
  }
}

function input(type, part, value, placeholder) {
  const el = document.createElement("input");
  el.type = type;
  if (type === "number") el.step = "any";
  el.dataset.part = part;
  el.value = value;
  if (placeholder) el.placeholder = placeholder;
  return el;
}

function vec3(part, values) {
  const xyz = document.createElement("div");
  xyz.className = "vec3";
  for (let k = 0; k < 3; k++) xyz.append(input("number", `${part}-${k}`, values[k] ?? ""));
  return xyz;
}

function labelled(text, el) {
  const label = document.createElement("label");
  label.className = "hint";
  label.append(text, el);
  return label;
}

function bounds(vertices) {
  if (!vertices.length) return [null, null];
  const lo = [...vertices[0]];
  const hi = [...vertices[0]];
  for (const p of vertices) {
    for (let k = 0; k < 3; k++) {
      lo[k] = Math.min(lo[k], p[k]);
      hi[k] = Math.max(hi[k], p[k]);
    }
  }
  return [lo, hi];
}

function message(err) {
  if (err instanceof ApiError && err.body) return detailMessage(err.body, err.message);
  return err.message || "request failed";
}
