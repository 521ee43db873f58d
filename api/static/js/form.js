// The new-job form: pre-filled from a built-in problem (GET /v1/builtins) or an uploaded
// part (POST /v1/workspaces) placed in the robot frame and previewed with the robot's base
// (POST /v1/workspaces/{id}/preview) as units and pose are edited, turned into a JobCreate
// body, with the server's 4xx messages shown next to the fields they name.

import { api, meta } from "./api.js";
import { VECS } from "./errors.js";
import { ObstacleTable } from "./obstacles.js";
import { $, $$, removeCell } from "./util.js";
import { View3D } from "./view3d.js";
import { UPLOAD, WorkspaceForm } from "./workspace.js";

const PARTS = ["base", "spine", "top"];
const UPLOAD_LABEL = "uploaded part (choose a file)";

export class JobForm extends WorkspaceForm {
  constructor(root, { onSubmitted }) {
    super(root);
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
    this.obstacles = new ObstacleTable(this);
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
      const row = t.closest("#obstacles-table tbody tr");
      if (row) this._clearError(`obstacles.${row.dataset.obstacle}`);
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
      $(`#ws-surface-box-min-${k}`, this.root).value = surface?.faces?.box?.[0]?.[k] ?? "";
      $(`#ws-surface-box-max-${k}`, this.root).value = surface?.faces?.box?.[1]?.[k] ?? "";
    }
    $("#clearance", this.root).value = spec.clearance ?? "";
    // boxes are edited in the table; a built-in's obstacle is kept as it is
    this.obstacles.fill(spec.obstacles);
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
    // the table's boxes and files after those the spec holds without a row (a built-in's)
    const rows = this.obstacles.read(this._clientErrors, (el, opts) => this._num(el, opts));
    const kept = (problem.obstacles || []).filter((o) => !o.box && !o.id);
    if (rows.length || problem.obstacles) problem.obstacles = [...kept, ...rows];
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
    status.textContent = "waiting for the obstacles' uploads…";
    await this.obstacles.settled();
    status.textContent = "";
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
