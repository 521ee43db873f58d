// The new-job form: pre-filled from a built-in problem (GET /v1/builtins) or an uploaded
// part (POST /v1/workspaces) placed in the robot frame and previewed with the robot's base
// (POST /v1/workspaces/{id}/preview) as units and pose are edited, turned into a JobCreate
// body, with the server's 4xx messages shown next to the fields they name.

import { api, ApiError, cleanMsg, meta } from "./api.js";
import { $, $$, fmt } from "./util.js";
import { View3D } from "./view3d.js";

const UPLOAD = "__upload__";
const VECS = ["base_position", "base_tangent", "base_normal"];
const PARTS = ["base", "spine", "top"];
// words in a plain {"detail": "..."} message that name a field, most specific first
const MENTIONS = [
  "base_position", "base_tangent", "base_normal", "r_min", "default_design", "population",
  "generations", "algorithm", "objectives", "objective", "alpha", "sigma", "epsilon", "payload", "mode",
  "workspace", "joints", "robot", "seed", "pitch", "max_angle", "approach", "clearance",
  "obstacles",
];
const PREVIEW_POINTS = 4000; // targets a preview draws (the summary counts them all)
const PREVIEW_DELAY_MS = 250; // after the last edit
const UPLOAD_LABEL = "uploaded part (choose a file)";
const REREAD_DELAY_MS = 400; // a refused file is read again this long after the last edit
const ALIASES = { robot: "joints", default_design: "joints", pitch: "workspace" };
// a box obstacle's corners, as its table row's inputs hold them
const CORNERS = ["min", "max"];

export class JobForm {
  constructor(root, { onSubmitted }) {
    this.root = root;
    this.onSubmitted = onSubmitted;
    this.builtins = {};
    this.base = null; // the spec the form was filled from (keeps fields the form lacks)
    this.upload = null; // {workspace summary, file name} of the last good upload
    this.uploading = null;
    this.rereadTimer = null;
    this.source = $("#ws-source", root);
    this.file = $("#stl-file", root);
    this.pitch = $("#ws-pitch", root);
    this.joints = $("#joints-table tbody", root);
    this.previewCanvas = $("#ws-view", root);
    this.preview = new View3D(this.previewCanvas);
    this.previewSeq = 0; // answers to older previews are dropped
    this.previewTimer = null;
    this.previewing = null;
    this._fillChoices();
    this.source.addEventListener("change", () => this._sourceChanged());
    this.file.addEventListener("change", () => this._fileChosen());
    // units, pose, pitch, the base or the joints edited: preview the upload placed anew; a
    // file the service refused is read again when its pitch or placement changes
    const edited = (t) => {
      if (this.source.value !== UPLOAD) return;
      if (this.upload && this._movesPreview(t)) this._schedulePreview();
      else if (!this.upload && this.file.files[0] && t.id.startsWith("ws-")) this._scheduleReread();
    };
    root.addEventListener("input", (e) => edited(e.target));
    root.addEventListener("change", (e) => {
      if (e.target.id === "ws-units") edited(e.target);
    });
    this.obstacles = $("#obstacles-table tbody", root);
    $("#add-obstacle", root).addEventListener("click", () => {
      this._addObstacle({ box: { min: ["", "", ""], max: ["", "", ""] } });
      this._renumberObstacles();
    });
    $("#add-joint", root).addEventListener("click", () => {
      this._addJoint({ base: 0, spine: [1, 20], top: 0, r_min: 10, mass: 1 });
      this._renumber();
    });
    root.addEventListener("submit", (e) => {
      e.preventDefault();
      this.submit();
    });
    root.addEventListener("input", (e) => {
      const t = e.target;
      const key =
        t.closest("[data-field]")?.dataset.field ||
        (t.closest("#obstacles-table") ? "obstacles" : "") ||
        (t === this.source || t === this.file || t.id.startsWith("ws-") ? "workspace" : "") ||
        t.id.replace(/-\d$/, "");
      if (key) this._clearError(key);
    });
  }

  /** The objective, mode, algorithm and file-unit choices, the file formats and the default
   * pitch: the service's own names and values (GET /v1/meta). */
  _fillChoices() {
    const choose = (id, options, value) => {
      const select = $(id, this.root);
      select.replaceChildren(...options);
      select.value = value;
    };
    const objectives = meta.objectives.map((o) => new Option(`${o.name} (${o.unit})`, o.name));
    choose("#objective", objectives, meta.default_objective);
    choose("#mode", meta.modes.map((m) => new Option(m, m)), meta.default_mode);
    choose("#algorithm", meta.algorithms.map((a) => new Option(a, a)), meta.default_algorithm);
    const ws = meta.workspace;
    const own = `${ws.default_units} (a ${ws.formats.step} file: its own)`;
    choose("#ws-units", [new Option(own, ""), ...ws.units.map((u) => new Option(u, u))], "");
    const meshes = Object.entries(ws.formats).filter(([k]) => k !== "csv").map(([, v]) => v);
    $("#ws-formats", this.root).textContent =
      `A watertight mesh (${meshes.slice(0, -1).join(", ")} or ${meshes.at(-1)}) or a ` +
      `${ws.formats.csv} file (x,y,z)`;
    this.file.accept = [...ws.suffixes, "application/octet-stream"].join(",");
  }

  async loadBuiltins() {
    try {
      this.builtins = (await api("/v1/builtins", { token: "" })) || {};
    } catch (err) {
      this._topError(`cannot load the built-in problems: ${err.message}`);
      this.builtins = {};
    }
    this.source.replaceChildren();
    for (const name of Object.keys(this.builtins)) {
      this.source.append(new Option(`built-in: ${name}`, name));
    }
    this.source.append(new Option(UPLOAD_LABEL, UPLOAD));
    const first = Object.keys(this.builtins)[0];
    if (first) {
      this.source.value = first;
      this.fill(this.builtins[first]);
    } else {
      this.source.value = UPLOAD;
      this.fill({
        workspace: { pitch: meta.workspace.default_pitch },
        robot: { joints: [{ spine: [1, 20], r_min: 10 }] },
      });
    }
    this._wsInfo();
  }

  _sourceChanged() {
    this.clearErrors();
    const name = this.source.value;
    if (name !== UPLOAD) {
      // a built-in chosen by hand: a file that was never read is no longer on screen
      clearTimeout(this.rereadTimer);
      if (!this.upload) this.file.value = "";
    }
    if (name !== UPLOAD && this.builtins[name]) this.fill(this.builtins[name]);
    else if (name === UPLOAD && !this.upload) this.file.click();
    this._wsInfo();
    if (name === UPLOAD && this.upload) this._preview();
  }

  /** Fill every field from a ProblemSpec (JSON). */
  fill(spec) {
    this.base = structuredClone(spec);
    const robot = spec.robot || {};
    this.pitch.value = spec.workspace?.pitch ?? meta.workspace.default_pitch;
    $("#name", this.root).value = spec.name ?? "";
    for (const vec of VECS) {
      const v = robot[vec] || [];
      for (let k = 0; k < 3; k++) $(`#${vec}-${k}`, this.root).value = v[k] ?? "";
    }
    $("#payload", this.root).value = robot.payload ?? "";
    this.joints.replaceChildren();
    const range = robot.joints && !Array.isArray(robot.joints) ? robot.joints : null;
    if (range) this._addJoint({ ...range.joint, ...(range.last || {}) });
    else for (const j of robot.joints || []) this._addJoint(j);
    this._renumber();
    $("#count-lo", this.root).value = range?.count?.[0] ?? "";
    $("#count-hi", this.root).value = range?.count?.[1] ?? "";
    $("#objective", this.root).value = spec.objective ?? meta.default_objective;
    $("#alpha", this.root).value = spec.alpha ?? "";
    const approach = spec.workspace?.approach;
    $("#max_angle", this.root).value = approach?.max_angle ?? "";
    for (let k = 0; k < 3; k++) $(`#approach-${k}`, this.root).value = approach?.direction?.[k] ?? "";
    $("#approach-normals", this.root).checked = Boolean(approach?.from_normals);
    const surface = spec.workspace?.surface;
    $("#ws-surface-spacing", this.root).value = surface?.spacing ?? "";
    $("#ws-surface-angle", this.root).value = surface?.faces?.max_angle ?? "";
    for (let k = 0; k < 3; k++) {
      $(`#ws-surface-normal-${k}`, this.root).value = surface?.faces?.normal?.[k] ?? "";
    }
    $("#clearance", this.root).value = spec.clearance ?? "";
    // boxes are edited in the table; a built-in's or an uploaded obstacle is kept as it is
    this.obstacles.replaceChildren();
    for (const o of spec.obstacles || []) if (o.box) this._addObstacle(o);
    this._renumberObstacles();
    this._showHeld(spec);
    if (spec.population) $("#population", this.root).value = spec.population;
    if (spec.generations) $("#generations", this.root).value = spec.generations;
  }

  /** The task constraints the form keeps from its spec without a field of their own. */
  _showHeld(spec) {
    const held = [];
    const approach = spec.workspace?.approach;
    if (approach && !approach.direction && !approach.from_normals) {
      held.push("each target has an approach direction");
    }
    for (const o of spec.obstacles || []) {
      if (!o.box) held.push(`obstacle ${o.label || o.builtin || o.id || "mesh"}`);
    }
    $("#constraints-info", this.root).textContent = held.length ? held.join(" · ") : "none";
  }

  _addObstacle(o) {
    const tr = document.createElement("tr");
    const label = document.createElement("input");
    label.type = "text";
    label.dataset.part = "label";
    label.placeholder = "label";
    label.value = o.label ?? "";
    const td0 = document.createElement("td");
    td0.append(label);
    tr.append(td0);
    for (const corner of CORNERS) {
      // a grid inside the cell: a cell that is itself a grid leaves the table's row
      const td = document.createElement("td");
      const xyz = document.createElement("div");
      xyz.className = "vec3";
      for (let k = 0; k < 3; k++) {
        const input = document.createElement("input");
        input.type = "number";
        input.step = "any";
        input.dataset.part = `${corner}-${k}`;
        input.value = o.box[corner]?.[k] ?? "";
        xyz.append(input);
      }
      td.append(xyz);
      tr.append(td);
    }
    tr.append(removeCell(tr, "remove this obstacle", () => {
      this._renumberObstacles();
      this._schedulePreview();
    }));
    this.obstacles.append(tr);
  }

  _renumberObstacles() {
    $$("tr", this.obstacles).forEach((tr, i) => {
      tr.dataset.obstacle = String(i);
      for (const input of tr.querySelectorAll("input")) input.id = `obstacle-${i}-${input.dataset.part}`;
    });
  }

  /** The box obstacles of the table, [{box: {min, max}, label?}] (errors collected). */
  _boxes() {
    return $$("tr", this.obstacles).map((tr, i) => {
      const box = {};
      for (const corner of CORNERS) {
        box[corner] = [0, 1, 2].map((k) =>
          this._num(`#obstacle-${i}-${corner}-${k}`, { required: true, key: "obstacles" }),
        );
        if (box[corner].some((v) => v === null)) {
          this._clientErrors.push(["obstacles", `obstacle ${i + 1}: give all six corner numbers`]);
        }
      }
      const label = $(`#obstacle-${i}-label`, tr).value.trim();
      return label ? { box, label } : { box };
    });
  }

  _addJoint(j) {
    const tr = document.createElement("tr");
    const cell = (cls, input, key) => {
      const td = document.createElement("td");
      td.className = cls;
      td.append(input);
      const err = document.createElement("div");
      err.className = "err";
      err.dataset.errorFor = key;
      td.append(err);
      td.dataset.field = key;
      return td;
    };
    const idx = document.createElement("td");
    idx.className = "idx";
    tr.append(idx);
    for (const part of PARTS) {
      const input = document.createElement("input");
      input.type = "text";
      input.dataset.part = part;
      input.placeholder = "0 or [lo, hi]";
      input.value = lengthText(j[part]);
      tr.append(cell("len", input, part));
    }
    for (const [key, step] of [["r_min", "any"], ["mass", "any"]]) {
      const input = document.createElement("input");
      input.type = "number";
      input.step = step;
      input.dataset.part = key;
      input.value = j[key] ?? (key === "mass" ? 1 : "");
      tr.append(cell("num", input, key));
    }
    tr.append(removeCell(tr, "remove this joint", () => this._renumber()));
    this.joints.append(tr);
  }

  _renumber() {
    $$("tr", this.joints).forEach((tr, i) => {
      tr.dataset.joint = String(i);
      tr.querySelector(".idx").textContent = String(i + 1);
      for (const td of tr.querySelectorAll("td[data-field]")) {
        const part = td.querySelector("input").dataset.part;
        const key = `joints.${i}.${part}`;
        td.dataset.field = key;
        td.querySelector(".err").dataset.errorFor = key;
        td.querySelector("input").id = `joint-${i}-${part}`;
      }
    });
  }

  /** The placement fields as a workspace block {units?, scale, rotation, translation}, or
   * null when one cannot be read (the error shown at the workspace). */
  _placement({ show = true } = {}) {
    // an empty field is its default (0, or 1 for the scale); text that is no number, NaN
    const num = (id, empty = 0) => {
      const el = $(`#${id}`, this.root);
      if (el.validity?.badInput) return NaN;
      const raw = el.value.trim();
      return raw === "" ? empty : Number(raw);
    };
    const out = { scale: num("ws-scale", 1) };
    const units = $("#ws-units", this.root).value;
    if (units) out.units = units;
    out.rotation = [0, 1, 2].map((k) => num(`ws-rotation-${k}`));
    out.translation = [0, 1, 2].map((k) => num(`ws-translation-${k}`));
    const bad = [out.scale, ...out.rotation, ...out.translation].some((x) => !Number.isFinite(x));
    if (bad) {
      if (show) this._setError("workspace", "scale, rotate and move take numbers");
      return null;
    }
    return out;
  }

  /** The workspace.surface block the surface fields give: undefined when the spacing is
   * empty (voxels), null when a field cannot be read (marked when show). */
  _surface({ show = true } = {}) {
    const raw = (id) => $(`#${id}`, this.root).value.trim();
    const spacing = raw("ws-surface-spacing");
    if (spacing === "") return undefined;
    const normal = [0, 1, 2].map((k) => raw(`ws-surface-normal-${k}`));
    const angle = raw("ws-surface-angle");
    const given = normal.filter((v) => v !== "").length;
    const numbers = [spacing, angle, ...normal].filter((v) => v !== "").map(Number);
    if (numbers.some((x) => !Number.isFinite(x)) || (given && given < 3) || (given === 3) !== (angle !== "")) {
      if (show) this._setError("workspace", "surface: a spacing, and a normal (x, y, z) with its angle");
      return null;
    }
    const out = { spacing: Number(spacing) };
    if (given === 3) out.faces = { normal: normal.map(Number), max_angle: Number(angle) };
    return out;
  }

  _movesPreview(t) {
    return (
      t.id.startsWith("ws-") ||
      t.id.startsWith("approach-") ||
      VECS.some((v) => t.id.startsWith(`${v}-`)) ||
      Boolean(t.closest?.("#joints-table")) ||
      Boolean(t.closest?.("#obstacles-table"))
    );
  }

  _schedulePreview() {
    clearTimeout(this.previewTimer);
    this.previewTimer = setTimeout(() => this._preview(), PREVIEW_DELAY_MS);
  }

  /** The upload placed as the form says, with the robot's base and reach (when the robot
   * fields can be read): summary, hints and the preview view. */
  async _preview() {
    clearTimeout(this.previewTimer);
    if (!this.upload || this.source.value !== UPLOAD) return;
    const placement = this._placement();
    if (!placement) return;
    const body = { ...placement, points: PREVIEW_POINTS };
    const pitch = this.pitch.value.trim();
    if (pitch !== "" && Number.isFinite(Number(pitch))) body.pitch = Number(pitch);
    const surface = this._surface();
    if (surface === null) return;
    if (surface) body.surface = surface;
    const robot = this._readBody().body?.problem?.robot;
    if (robot && Array.isArray(robot.joints)) body.robot = robot; // a count range: no preview robot
    const seq = ++this.previewSeq;
    const info = $("#ws-info", this.root);
    info.dataset.state = "previewing";
    const job = (async () => {
      try {
        const ws = await api(`/v1/workspaces/${encodeURIComponent(this.upload.ws.id)}/preview`, {
          method: "POST",
          json: body,
        });
        if (seq !== this.previewSeq) return;
        this._clearError("workspace");
        this.upload.ws = ws;
        this._wsInfo();
        this._showPreview(ws);
      } catch (err) {
        if (seq !== this.previewSeq) return;
        info.dataset.state = "error";
        if (err instanceof ApiError && err.status === 422 && Array.isArray(err.body?.detail)) {
          this.showErrors(err, { fieldOf: (loc) => this.previewFieldFor(loc) });
        } else {
          this._setError("workspace", err.message);
        }
      }
    })();
    this.previewing = job;
    await job;
    if (this.previewing === job) this.previewing = null;
  }

  _showPreview(ws) {
    const base = ws.base;
    const targets = ws.points || [];
    this.previewCanvas.hidden = false;
    const view = {
      targets,
      base: base ? base.position : null,
      base_tangent: base ? base.tangent : null,
      obstacles: this._previewBoxes(),
    };
    // one approach direction for every target: an arrow at each drawn one
    const dir = [0, 1, 2].map((k) => Number($(`#approach-${k}`, this.root).value));
    const norm = Math.hypot(...dir);
    const given = [0, 1, 2].every((k) => $(`#approach-${k}`, this.root).value.trim() !== "");
    if (given && norm > 0) view.directions = targets.map(() => dir.map((v) => v / norm));
    // from the normals: each surface target's inward normal, the way the tool arrives
    else if ($("#approach-normals", this.root).checked && ws.normals) {
      view.directions = ws.normals.map((n) => n.map((v) => -v));
    }
    this.preview.setView(view);
  }

  /** The table's boxes as meshes for the preview ({vertices, faces}); unreadable rows are
   * left out (Submit names them). */
  _previewBoxes() {
    const out = [];
    for (const tr of $$("tr", this.obstacles)) {
      const read = (corner) =>
        [0, 1, 2].map((k) => Number(tr.querySelector(`[data-part="${corner}-${k}"]`).value));
      const lo = read("min");
      const hi = read("max");
      if (![...lo, ...hi].every(Number.isFinite)) continue;
      const vertices = [];
      for (let i = 0; i < 8; i++) {
        vertices.push([i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]]);
      }
      // two triangles per face of the cube whose corners are numbered by their bits
      const quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];
      const faces = quads.flatMap(([a, b, c, d]) => [[a, b, c], [a, c, d]]);
      out.push({ vertices, faces });
    }
    return out;
  }

  _hidePreview() {
    this.previewSeq++;
    clearTimeout(this.previewTimer);
    this.previewCanvas.hidden = true;
    this.preview.setView(null);
  }

  /** A file chosen: from now on the form is about that file, whether or not the service
   * accepts it; it never falls back to a built-in problem on its own. */
  _fileChosen() {
    const f = this.file.files[0];
    if (!f) return;
    this.upload = null;
    this.source.value = UPLOAD;
    this._uploadLabel(`reading ${f.name}…`);
    const name = $("#name", this.root);
    const stem = f.name.replace(/\.[^.]*$/, "");
    if (!name.value.trim() || this.builtins[name.value.trim()]) name.value = stem;
    this._wsInfo();
    this._upload();
  }

  _uploadLabel(text) {
    this.source.querySelector(`option[value="${UPLOAD}"]`).textContent = text;
  }

  _scheduleReread() {
    clearTimeout(this.rereadTimer);
    this.rereadTimer = setTimeout(() => this._upload(), REREAD_DELAY_MS);
  }

  async _upload() {
    clearTimeout(this.rereadTimer);
    this.rereadTimer = null;
    const f = this.file.files[0];
    this.clearErrors();
    if (!f) return;
    const placement = this._placement();
    if (!placement) return;
    const form = new FormData();
    form.append("file", f, f.name);
    const pitch = this.pitch.value.trim();
    if (pitch) form.append("pitch", pitch);
    const surface = this._surface();
    if (surface === null) return;
    if (surface) form.append("surface", JSON.stringify(surface));
    for (const [k, v] of Object.entries(placement)) {
      form.append(k, Array.isArray(v) ? JSON.stringify(v) : String(v));
    }
    const info = $("#ws-info", this.root);
    info.classList.remove("ok");
    info.textContent = `uploading ${f.name}…`;
    const job = (async () => {
      try {
        const ws = await api("/v1/workspaces", { method: "POST", form });
        this.upload = { ws, file: f.name };
        this._uploadLabel(`uploaded: ${f.name}`);
        this.source.value = UPLOAD;
        this._wsInfo();
        await this._preview(); // with the robot's base and the targets to draw
      } catch (err) {
        this.upload = null;
        this._hidePreview();
        // the form stays on this file: Submit refuses until it is read
        this._uploadLabel(`not read: ${f.name}`);
        info.dataset.state = "refused";
        info.textContent =
          `${f.name} was refused: fix the marked field (units, pitch or placement) and it ` +
          "is read again";
        if (err instanceof ApiError && err.status === 422 && Array.isArray(err.body?.detail)) {
          this.showErrors(err, { fieldOf: () => "workspace" }); // the upload's form fields
        } else {
          this._setError("workspace", `${f.name}: ${err.message}`);
        }
      }
    })();
    this.uploading = job;
    await job;
    if (this.uploading === job) this.uploading = null;
  }

  _wsInfo() {
    const info = $("#ws-info", this.root);
    const warnings = $("#ws-warnings", this.root);
    info.classList.remove("ok");
    for (const k of ["targets", "bounds", "centroid", "state"]) delete info.dataset[k];
    warnings.replaceChildren();
    warnings.hidden = true;
    const uploaded = this.source.value === UPLOAD;
    if (!uploaded || !this.upload) this._hidePreview();
    if (uploaded) {
      if (!this.upload) {
        const f = this.file.files[0];
        info.textContent = f
          ? `reading ${f.name}…`
          : "choose a part: a mesh or point file, in any unit (set it below)";
        return;
      }
      const ws = this.upload.ws;
      const [lo, hi] = ws.bounds || [[], []];
      const v = (p) => `[${p.map((x) => fmt(x)).join(", ")}]`;
      // a STEP file states its own unit (its reader converts it to metres)
      const unit = ws.stated_units ? `${ws.stated_units} (stated by the file)` : ws.units;
      const read = ws.format ? `${ws.format.toUpperCase()} in ${unit} · ` : "";
      let text =
        `${read}${ws.n_targets} targets · ` +
        (this._surface({ show: false }) ? "on the surface" : `pitch ${fmt(ws.pitch)} cm`) +
        ` · bounds ${v(lo)} – ` +
        `${v(hi)} cm (robot frame) · ${ws.bodies} ${ws.bodies === 1 ? "body" : "bodies"} · ` +
        `volume ${fmt(ws.volume)} cm³`;
      if (ws.base) {
        text += ` · nearest target ${fmt(ws.base.nearest_target)} cm from the base, ` +
          `longest reach ${fmt(ws.base.longest_reach)} cm`;
      }
      info.textContent = text;
      info.classList.add("ok");
      info.dataset.targets = String(ws.n_targets);
      info.dataset.bounds = JSON.stringify(ws.bounds);
      if (ws.centroid) info.dataset.centroid = JSON.stringify(ws.centroid);
      info.dataset.state = "ready";
      for (const w of ws.warnings || []) {
        const li = document.createElement("li");
        li.textContent = w;
        warnings.append(li);
      }
      warnings.hidden = !warnings.children.length;
    } else {
      info.textContent = `built-in workspace of ${this.source.value}`;
    }
  }

  // ------------------------------------------------------------------ building the spec
  _num(sel, { required = false, key } = {}) {
    const el = typeof sel === "string" ? $(sel, this.root) : sel;
    const raw = el.value.trim();
    if (el.validity?.badInput) {
      this._clientErrors.push([key, "enter a number"]);
      return undefined;
    }
    if (raw === "") return required ? null : undefined;
    return Number(raw);
  }

  /** The JobCreate body, or null when a field cannot be read (errors shown). */
  build() {
    const { body, errors } = this._readBody();
    if (errors.length) {
      for (const [key, msg] of errors) this._setError(key, msg);
      this._topError("Some fields cannot be read: see the marked fields.");
      this._focusFirstError();
      return null;
    }
    return body;
  }

  /** {body, errors}: the JobCreate body the fields give, and the fields that cannot be
   * read ([key, message] pairs; then body is null). Shows nothing. */
  _readBody() {
    this._clientErrors = [];
    const problem = structuredClone(this.base || {});
    delete problem.default_design; // the design variables may have changed
    const pitch = this._num(this.pitch, { key: "workspace" });
    if (this.source.value === UPLOAD) {
      if (!this.upload) {
        const f = this.file.files[0];
        this._clientErrors.push([
          "workspace",
          f ? `${f.name} was not accepted: fix it or choose another file` : "choose a part file first",
        ]);
      }
      // the same placement block the preview used
      const placement = this._placement({ show: false });
      if (!placement) this._clientErrors.push(["workspace", "scale, rotate and move take numbers"]);
      problem.workspace = {
        id: this.upload?.ws.id ?? "",
        pitch: pitch ?? meta.workspace.default_pitch,
        ...placement,
      };
      const surface = this._surface({ show: false });
      if (surface === null) {
        this._clientErrors.push(["workspace", "surface: a spacing, and a normal with its angle"]);
      } else if (surface) problem.workspace.surface = surface;
    } else {
      problem.workspace = { builtin: this.source.value };
      if (pitch !== undefined) problem.workspace.pitch = pitch;
    }
    const name = $("#name", this.root).value.trim();
    if (name) problem.name = name;
    else delete problem.name;
    const robot = { ...(problem.robot || {}) };
    for (const vec of VECS) {
      robot[vec] = [0, 1, 2].map((k) => this._num(`#${vec}-${k}`, { required: true, key: vec }));
    }
    const payload = this._num("#payload", { key: "payload" });
    if (payload === undefined) delete robot.payload;
    else robot.payload = payload;
    robot.joints = $$("tr", this.joints).map((tr, i) => {
      const j = {};
      for (const part of PARTS) {
        const input = tr.querySelector(`input[data-part="${part}"]`);
        const parsed = parseLength(input.value);
        if (parsed === undefined) continue;
        if (parsed === null) {
          this._clientErrors.push([`joints.${i}.${part}`, "a number (fixed) or [lo, hi] (free)"]);
          continue;
        }
        j[part] = parsed;
      }
      for (const key of ["r_min", "mass"]) {
        const v = this._num(tr.querySelector(`input[data-part="${key}"]`), {
          required: key === "r_min",
          key: `joints.${i}.${key}`,
        });
        if (v !== undefined) j[key] = v;
      }
      return j;
    });
    // a joint-count range: every joint as the first row, its top on the last joint only
    const lo = this._num("#count-lo", { key: "count" });
    const hi = this._num("#count-hi", { key: "count" });
    if (lo !== undefined || hi !== undefined) {
      if (lo === undefined || hi === undefined) {
        this._clientErrors.push(["count", "give the fewest and the most joints, or neither"]);
      } else if (robot.joints.length) {
        const { top, ...joint } = robot.joints[0];
        robot.joints = { count: [lo, hi], joint, last: top === undefined ? {} : { top } };
      }
    }
    problem.robot = robot;
    problem.objective = $("#objective", this.root).value;
    const alpha = this._num("#alpha", { key: "alpha" });
    if (alpha === undefined) delete problem.alpha;
    else problem.alpha = alpha;
    const maxAngle = this._num("#max_angle", { key: "max_angle" });
    const direction = [0, 1, 2].map((k) => this._num(`#approach-${k}`, { key: "approach" }));
    const given = direction.filter((v) => v !== undefined).length;
    if (given && given < 3) this._clientErrors.push(["approach", "give x, y and z, or none"]);
    const fromNormals = $("#approach-normals", this.root).checked;
    if (maxAngle !== undefined) {
      problem.workspace.approach = { max_angle: maxAngle };
      if (given === 3) problem.workspace.approach.direction = direction;
      if (fromNormals) problem.workspace.approach.from_normals = true;
    } else if (given === 3 || fromNormals) {
      this._clientErrors.push(["max_angle", "an approach direction needs a max angle"]);
    }
    const boxes = this._boxes();
    const kept = (problem.obstacles || []).filter((o) => !o.box);
    if (boxes.length || problem.obstacles) problem.obstacles = [...kept, ...boxes];
    const clearance = this._num("#clearance", { key: "clearance" });
    if (clearance === undefined) delete problem.clearance;
    else problem.clearance = clearance;
    const body = {
      problem,
      algorithm: $("#algorithm", this.root).value,
      mode: $("#mode", this.root).value,
    };
    for (const key of ["population", "generations", "seed"]) {
      const v = this._num(`#${key}`, { key });
      if (v !== undefined) body[key] = v;
    }
    // a front: NSGA-II over these objectives, down to the problem's alpha
    const objectives = $("#objectives", this.root).value.split(",").map((t) => t.trim()).filter(Boolean);
    if (objectives.length) {
      body.objectives = objectives;
      delete body.algorithm;
    }
    const errors = this._clientErrors;
    return { body: errors.length ? null : body, errors };
  }

  async submit() {
    const btn = $("#submit-job", this.root);
    const status = $("#form-status", this.root);
    this.clearErrors();
    if (this.rereadTimer) this._upload(); // an edit the refused file has not been read with
    if (this.uploading) {
      status.textContent = "waiting for the upload…";
      await this.uploading;
    }
    if (this.previewing) await this.previewing;
    const body = this.build();
    if (!body) return;
    btn.disabled = true;
    status.textContent = "submitting…";
    try {
      const job = await api("/v1/jobs", { method: "POST", json: body });
      status.textContent = `submitted job ${job.id.slice(0, 8)}`; // its state is the job view's
      this.onSubmitted?.(job, body);
    } catch (err) {
      status.textContent = "";
      this.showErrors(err);
    } finally {
      btn.disabled = false;
    }
  }

  // ------------------------------------------------------------------ errors
  _errorEl(key) {
    return this.root.querySelector(`[data-error-for="${CSS.escape(key)}"]`);
  }

  /** The form field key an API error location names, or null. */
  fieldFor(loc) {
    const p = loc.filter((x) => x !== "body").map(String);
    if (p[0] === "problem") {
      p.shift();
      if (p[0] === "robot") {
        p.shift();
        if (!p.length) return "joints";
      } else if (p[0] === "workspace") {
        if (p[1] !== "approach") return "workspace";
        return p[2] === "max_angle" ? "max_angle" : "approach";
      } else if (p[0] === "obstacles") return "obstacles";
      else if (p[0] === "default_design") return "joints";
    }
    for (let n = p.length; n > 0; n--) {
      const key = p.slice(0, n).join(".");
      if (this._errorEl(key)) return key;
    }
    return null;
  }

  /** The form field a preview's refusal names (POST /v1/workspaces/{id}/preview): the
   * robot's field for its robot (the base, the joints), else the workspace's (the
   * placement and pitch). */
  previewFieldFor(loc) {
    const p = loc.filter((x) => x !== "body");
    if (p[0] !== "robot") return "workspace";
    return this.fieldFor(["problem", ...p]) || "joints";
  }

  /** The field a plain message names (the first field name it mentions), or null. */
  fieldMentioned(msg) {
    let best = null;
    for (const word of MENTIONS) {
      const m = new RegExp(`(^|[^A-Za-z_])${word}([^A-Za-z_]|$)`).exec(msg);
      if (m && (best === null || m.index < best.index)) best = { index: m.index, word };
    }
    if (!best) return null;
    // a dotted path is the most specific mention ("workspace: approach.direction is needed")
    const approach = /approach\.(direction|max_angle)/.exec(msg);
    if (approach) return approach[1] === "direction" ? "approach" : "max_angle";
    const joint = /joints\.(\d+)\.(base|spine|top|r_min|mass)/.exec(msg);
    if (joint && this._errorEl(`joints.${joint[1]}.${joint[2]}`)) {
      return `joints.${joint[1]}.${joint[2]}`;
    }
    const key = ALIASES[best.word] || best.word;
    return this._errorEl(key) ? key : null;
  }

  /** Show an ApiError: FastAPI's list next to the fields (fieldOf(loc) names the field of
   * an entry; default a job's), a plain detail where it belongs. */
  showErrors(err, { fieldOf = (loc) => this.fieldFor(loc) } = {}) {
    const detail = err instanceof ApiError ? err.body?.detail : undefined;
    const top = [];
    if (Array.isArray(detail)) {
      for (const e of detail) {
        const loc = Array.isArray(e.loc) ? e.loc : [];
        const key = fieldOf(loc);
        const msg = cleanMsg(e.msg);
        if (key) this._setError(key, msg);
        else top.push(`${loc.filter((x) => x !== "body").join(".") || "request"}: ${msg}`);
      }
      if (!top.length) this._topError(`The server refused the job (${err.status}): see the marked fields.`);
    } else {
      const msg = err.message || "request failed";
      const key = err.status >= 400 && err.status < 500 ? this.fieldMentioned(msg) : null;
      if (key) {
        this._setError(key, msg);
        this._topError(`The server refused the job (${err.status}): see the marked field.`);
      } else top.push(err.status ? `${err.status}: ${msg}` : msg);
    }
    if (top.length) this._topError(top.join("\n"));
    this._focusFirstError();
  }

  _setError(key, msg) {
    const el = this._errorEl(key) || this._errorEl("joints");
    if (!el) {
      this._topError(`${key}: ${msg}`);
      return;
    }
    el.textContent = el.textContent ? `${el.textContent}\n${msg}` : msg;
    for (const input of this._inputsOf(key)) input.classList.add("invalid");
  }

  _inputsOf(key) {
    const cell = this.root.querySelector(`td[data-field="${CSS.escape(key)}"]`);
    if (cell) return $$("input", cell);
    if (key === "workspace") return [this.source, this.pitch];
    if (VECS.includes(key) || key === "approach") {
      return [0, 1, 2].map((k) => $(`#${key}-${k}`, this.root));
    }
    if (key === "obstacles") return $$("input", this.obstacles);
    const el = $(`#${CSS.escape(key)}`, this.root);
    return el ? [el] : [];
  }

  _clearError(key) {
    const el = this._errorEl(key);
    if (el) el.textContent = "";
    for (const input of this._inputsOf(key)) input.classList.remove("invalid");
  }

  _topError(msg) {
    const el = $("#form-error", this.root);
    el.textContent = msg;
    el.hidden = false;
  }

  _focusFirstError() {
    const el =
      $$(".err", this.root).find((e) => e.textContent) ||
      ($("#form-error", this.root).hidden ? null : $("#form-error", this.root));
    el?.scrollIntoView({ block: "center", behavior: "smooth" });
  }

  clearErrors() {
    for (const el of $$("[data-error-for]", this.root)) el.textContent = "";
    for (const el of $$(".invalid", this.root)) el.classList.remove("invalid");
    const top = $("#form-error", this.root);
    top.textContent = "";
    top.hidden = true;
  }
}

/** A length as the form shows it: "12" (fixed) or "[4, 30]" (free). */
export function lengthText(v) {
  if (v === undefined || v === null) return "0";
  if (typeof v === "number") return String(v);
  if (Array.isArray(v)) return `[${v.join(", ")}]`;
  if (Array.isArray(v.bounds)) return `[${v.bounds.join(", ")}]`;
  if (typeof v.value === "number") return String(v.value);
  return "";
}

/** "12" -> 12, "[4, 30]" or "4, 30" -> [4, 30], "" -> undefined, otherwise null. */
export function parseLength(text) {
  const t = text.trim();
  if (!t) return undefined;
  const inner = t.replace(/^\[/, "").replace(/\]$/, "").trim();
  const parts = inner.split(/\s*[,;]\s*|\s+/).filter(Boolean);
  const nums = parts.map(Number);
  if (!parts.length || nums.some((x) => !Number.isFinite(x))) return null;
  if (nums.length === 1 && !t.startsWith("[")) return nums[0];
  if (nums.length === 2) return nums;
  return null;
}

/** A table cell with a × button that removes row tr, then calls after(). */
function removeCell(tr, title, after) {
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
