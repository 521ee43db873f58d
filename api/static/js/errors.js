// The form's errors: a server's 4xx answer (FastAPI's list of {loc, msg} or a plain
// detail) shown next to the field it names, the fields marked, and the form's top message.
// JobForm's base class; the field keys are the data-error-for attributes of the page.

import { ApiError, cleanMsg } from "./api.js";
import { $, $$ } from "./util.js";

export const VECS = ["base_position", "base_tangent", "base_normal"];
// words in a plain {"detail": "..."} message that name a field, most specific first
const MENTIONS = [
  "base_position", "base_tangent", "base_normal", "r_min", "default_design", "population",
  "generations", "algorithm", "objectives", "objective", "alpha", "sigma", "epsilon", "payload", "mode",
  "workspace", "joints", "robot", "seed", "pitch", "max_angle", "approach", "clearance",
  "obstacles",
];
const ALIASES = { robot: "joints", default_design: "joints", pitch: "workspace" };

export class FormErrors {
  constructor(root) {
    this.root = root;
  }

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
      } else if (p[0] === "obstacles") {
        // an obstacle's own row when the location names one (obstacles.2.translation)
        return p.length > 1 && this._errorEl(`obstacles.${p[1]}`) ? `obstacles.${p[1]}` : "obstacles";
      } else if (p[0] === "default_design") return "joints";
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
    if (key === "obstacles") return $$("#obstacles-table input", this.root);
    const row = /^obstacles\.(\d+)$/.exec(key);
    if (row) return $$(`#obstacles-table tr[data-obstacle="${row[1]}"] input`, this.root);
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
