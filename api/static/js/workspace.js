// The workspace part of the new-job form: an uploaded part (POST /v1/workspaces) placed in
// the robot frame (units, scale, rotation, translation), its surface targets and faces, and
// its preview with the robot's base, the obstacles and the approach arrows (POST
// /v1/workspaces/{id}/preview) as the fields are edited. JobForm's base class.

import { api, ApiError, meta } from "./api.js";
import { FormErrors, VECS } from "./errors.js";
import { $, fmt } from "./util.js";

export const UPLOAD = "__upload__";
const PREVIEW_POINTS = 4000; // targets a preview draws (the summary counts them all)
const PREVIEW_DELAY_MS = 250; // after the last edit
const REREAD_DELAY_MS = 400; // a refused file is read again this long after the last edit

export class WorkspaceForm extends FormErrors {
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
   * empty (voxels), null when a field cannot be read (marked when show). Its faces: a
   * normal cone (normal and angle) and/or a box (two corners), each all given or none. */
  _surface({ show = true } = {}) {
    const raw = (id) => $(`#${id}`, this.root).value.trim();
    const spacing = raw("ws-surface-spacing");
    if (spacing === "") return undefined;
    const normal = [0, 1, 2].map((k) => raw(`ws-surface-normal-${k}`));
    const angle = raw("ws-surface-angle");
    const corners = ["min", "max"].map((c) => [0, 1, 2].map((k) => raw(`ws-surface-box-${c}-${k}`)));
    const given = normal.filter((v) => v !== "").length;
    const inBox = corners.flat().filter((v) => v !== "").length;
    const numbers = [spacing, angle, ...normal, ...corners.flat()].filter((v) => v !== "").map(Number);
    const bad = (msg) => {
      if (show) this._setError("workspace", msg);
      return null;
    };
    if (numbers.some((x) => !Number.isFinite(x)) || (given && given < 3) || (given === 3) !== (angle !== "")) {
      return bad("surface: a spacing, and a normal (x, y, z) with its angle");
    }
    if (inBox && inBox < 6) return bad("surface faces box: give both corners (x, y, z each), or neither");
    const out = { spacing: Number(spacing) };
    if (given === 3) out.faces = { normal: normal.map(Number), max_angle: Number(angle) };
    if (inBox) out.faces = { ...out.faces, box: corners.map((c) => c.map(Number)) };
    return out;
  }

  _movesPreview(t) {
    return (
      t.id.startsWith("ws-") ||
      t.id.startsWith("approach-") ||
      t.id === "max_angle" ||
      VECS.some((v) => t.id.startsWith(`${v}-`)) ||
      Boolean(t.closest?.("#joints-table")) ||
      // a file obstacle's own edits place it anew (ObstacleTable), then redraw
      Boolean(t.closest?.('#obstacles-table tr[data-kind="box"]'))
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
      obstacles: this.obstacles.meshes(),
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
    // a point file's own directions (nx, ny, nz), which a max angle alone applies
    else if (ws.directions && $("#max_angle", this.root).value.trim() !== "") {
      view.directions = ws.directions;
    }
    this.preview.setView(view);
  }

  /** The preview drawn again from its last answer (an obstacle placed anew). */
  redraw() {
    if (this.upload?.ws?.points && !this.previewCanvas.hidden) this._showPreview(this.upload.ws);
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
      const own = ws.directions ? " with their own approach directions (nx, ny, nz)" : "";
      let text =
        `${read}${ws.n_targets} targets${own} · ` +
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
}
