// The job view: one job's progress live (event stream, else polling), its best design so
// far, its result (3D view, lengths, motor sizing, downloads), cancel, resume, run longer.

import { api, ApiError, auth, FINAL, streamEvents } from "./api.js";
import { frontNote, pointView, renderCounts, renderFront } from "./kinds.js";
import { drawPlot } from "./plot.js";
import { $, download, fmt, historyCsv, pct, setText, sleep } from "./util.js";
import { View3D } from "./view3d.js";

const POLL_EVERY_MS = 2000;
const STREAM_RETRIES = 3;

export class JobView {
  /** onJob(job): a job's newer summary, for the list; onOpen(id): show another job. */
  constructor({ onJob, onOpen }) {
    this.onJob = onJob;
    this.onOpen = onOpen;
    this.id = null;
    this.ctrl = null;
    this.view3d = new View3D($("#view3d"));
    this.plot = $("#plot");
    new ResizeObserver(() => this.requestPlot()).observe(this.plot);
    $("#cancel-btn").addEventListener("click", () => this.cancel());
    $("#resume-btn").addEventListener("click", () => this.resume());
    $("#download-json").addEventListener("click", () => this.downloadJson());
    $("#download-csv").addEventListener("click", () => this.downloadCsv());
    // the design handed on (GET /v1/jobs/{id}/poses.csv and /export, as crdesign export)
    for (const [sel, path] of [["#download-report", "report.html"], ["#download-poses", "poses.csv"],
                               ["#download-step", "export?format=step"],
                               ["#download-stl", "export?format=stl"]]) {
      $(sel).addEventListener("click", () => this.downloadFile(path));
    }
    $("#proj-toggle").addEventListener("click", () => {
      this.view3d.setPerspective(!this.view3d.perspective);
      this._projLabel();
    });
    $("#view-reset").addEventListener("click", () => this.view3d.reset());
    this._projLabel();
    this.plotPending = false;
  }

  _projLabel() {
    // the button names the projection it switches to
    setText($("#proj-toggle"), this.view3d.perspective ? "Orthographic" : "Perspective");
  }

  close() {
    this.ctrl?.abort();
    this.ctrl = null;
    this.id = null;
    $("#job-view").hidden = true;
  }

  open(id) {
    this.close();
    this.id = id;
    this.ctrl = new AbortController();
    this.job = null;
    this.history = [];
    this.result = null;
    this.summary = null;
    this.best = null;
    this.unit = "";
    this.names = [];
    this.bounds = null;
    setText($("#job-id"), id);
    $("#job-id").title = id;
    setText($("#gen-count"), "0");
    setText($("#gen-total"), "–");
    setText($("#evals"), "–");
    setText($("#best-objective"), "–");
    setText($("#best-reach"), "–");
    setText($("#stream-status"), "");
    delete $("#job-view").dataset.transport;
    $("#job-error").hidden = true;
    $("#job-warnings").hidden = true;
    $("#job-warnings").replaceChildren();
    delete $("#job-warnings").dataset.said;
    $("#progress-bar").style.width = "0";
    $("#lengths-table tbody").replaceChildren();
    $("#sizing-table tbody").replaceChildren();
    setText($("#lengths-note"), "");
    this.plot.dataset.points = "0";
    $("#counts-view").hidden = true;
    $("#front-view").hidden = true;
    $("#counts-table tbody").replaceChildren();
    delete $("#counts-table tbody").dataset.key;
    $("#front-table tbody").replaceChildren();
    $("#front-plot").replaceChildren();
    $("#front-plot").dataset.points = "0";
    this._show3d(false, "The 3D view appears when the job has succeeded.");
    $("#resume-box").hidden = true;
    this.view3d.setView(null);
    this._state("queued");
    $("#job-view").hidden = false;
    this.requestPlot();
    this.run(id, this.ctrl.signal);
  }

  alive(id, signal) {
    return !signal.aborted && this.id === id;
  }

  async run(id, signal) {
    try {
      const job = await api(`/v1/jobs/${encodeURIComponent(id)}`, { signal });
      if (!this.alive(id, signal)) return;
      this.apply(job);
      if (!FINAL.has(job.state)) await this.follow(id, signal);
      if (!this.alive(id, signal)) return;
      await this.finish(id, signal);
    } catch (e) {
      if (e.name === "AbortError" || !this.alive(id, signal)) return;
      this._error(e.status === 404 ? "No such job (of yours)." : e.message);
    }
  }

  /** Live updates: the event stream, retried with Last-Event-ID, then polling. */
  async follow(id, signal) {
    const cursor = { lastEventId: null };
    let failures = 0;
    while (this.alive(id, signal)) {
      try {
        setText($("#stream-status"), failures ? "reconnecting…" : "connecting…");
        const { final } = await streamEvents(id, {
          cursor,
          signal,
          onOpen: () => {
            $("#job-view").dataset.transport = "stream";
            setText($("#stream-status"), "● live");
          },
          onEvent: (ev) => this.onEvent(ev),
        });
        if (final) {
          setText($("#stream-status"), "");
          return;
        }
        failures += 1; // closed without a final state: resume from the cursor
      } catch (e) {
        if (e.name === "AbortError" || !this.alive(id, signal)) return;
        if (e instanceof ApiError && (e.status === 401 || e.status === 404)) throw e;
        failures += 1;
      }
      if (FINAL.has(this.job?.state)) return;
      if (failures >= STREAM_RETRIES) break;
      await sleep(500 * failures, signal);
    }
    await this.poll(id, signal);
  }

  async poll(id, signal) {
    $("#job-view").dataset.transport = "polling";
    setText($("#stream-status"), "polling every 2 s");
    while (this.alive(id, signal)) {
      try {
        const job = await api(`/v1/jobs/${encodeURIComponent(id)}`, { signal });
        if (!this.alive(id, signal)) return;
        this.apply(job);
        if (FINAL.has(job.state)) {
          setText($("#stream-status"), "polling (the event stream was unavailable)");
          return;
        }
      } catch (e) {
        if (e.name === "AbortError" || !this.alive(id, signal)) return;
        if (e instanceof ApiError && (e.status === 401 || e.status === 404)) throw e;
        setText($("#stream-status"), `polling (last try failed: ${e.message})`);
      }
      await sleep(POLL_EVERY_MS, signal);
    }
  }

  async finish(id, signal) {
    const job = await api(`/v1/jobs/${encodeURIComponent(id)}`, { signal });
    if (!this.alive(id, signal)) return;
    this.apply(job);
    const run = (job.kind || "run") === "run";
    const partial = job.state === "cancelled" && run;
    if (job.state !== "succeeded" && !partial) {
      this._show3d(false, `No design to show: the job ${job.state}.`);
      if (job.kind === "front" && job.state === "cancelled") this._offerResume(job, { generations_done: job.generation });
      return;
    }
    setText($("#view-note"), partial ? "certifying the best so far…" : "loading the result…");
    const result = await this._result(id, signal);
    if (!this.alive(id, signal)) return;
    if (run) this._offerResume(job, result);
    if (job.kind === "front") this._offerResume(job, { generations_done: result.history.length });
    if (result === null) {
      this._show3d(false, "No design to show: the job was cancelled before its first generation was recorded.");
      return;
    }
    this.result = result;
    this._state(job.state);
    if (job.kind === "counts") return this._finishCounts(job, result);
    if (job.kind === "front") return this._finishFront(job, result);
    if (result.history) this.history = result.history;
    if (result.best) {
      this.best = {
        objective: result.best.objective,
        reachability: result.best.reachability,
        x: result.best.x,
        lengths: result.best.lengths,
      };
    }
    this.renderNumbers();
    this.renderSizing(result.best?.motor_sizing);
    if (result.view) {
      this._show3d(true);
      this.view3d.setView(result.view);
      setText($("#legend-reached"), String(result.view.reached.filter(Boolean).length));
      setText($("#legend-missed"), String(result.view.reached.filter((r) => !r).length));
    } else {
      this._show3d(false, "The job found no feasible design: nothing to draw.");
    }
  }

  /** The job's result; a cancelled run's best so far is waited for while a worker
   * certifies it (409 with Retry-After), and null when there is none. */
  async _result(id, signal) {
    const path = `/v1/jobs/${encodeURIComponent(id)}/result`;
    for (let tries = 0; ; tries += 1) {
      try {
        return await api(path, { signal });
      } catch (e) {
        if (!(e instanceof ApiError && e.status === 409)) throw e;
        if (!e.retryAfter) return null;
        if (tries >= 60) throw e;
        await sleep(1000 * e.retryAfter, signal);
      }
    }
  }

  /** Resume (a cancelled run, to its generations) or run longer (a succeeded run). */
  _offerResume(job, result) {
    const done = result?.generations_done ?? 0;
    const cancelled = job.state === "cancelled";
    setText($("#resume-btn"), cancelled ? "Resume" : "Run longer");
    $("#resume-btn").title = cancelled
      ? `continue from generation ${done}: the same result as a run never cancelled`
      : `continue this run's search past its ${done} generations`;
    const gens = $("#resume-gens");
    gens.min = String(done + 1);
    gens.value = String(cancelled ? Math.max(job.generations, done + 1) : done + Math.max(5, Math.round(done / 2)));
    $("#resume-btn").disabled = false;
    $("#resume-box").hidden = false;
  }

  async resume() {
    const id = this.id;
    if (!id) return;
    const generations = Number($("#resume-gens").value);
    $("#resume-btn").disabled = true;
    try {
      const job = await api(`/v1/jobs/${encodeURIComponent(id)}/resume`, {
        method: "POST",
        json: { generations },
      });
      this.onJob(job);
      this.onOpen(job.id);
    } catch (e) {
      if (this.id !== id) return;
      this._error(`Resume: ${e.message}`);
      $("#resume-btn").disabled = false;
    }
  }

  /** A range job's end: its counts, the overall best marked, and that design's numbers. */
  _finishCounts(job, summary) {
    this.summary = summary;
    this._renderKind();
    const best = summary.best;
    this._show3d(false, best
      ? `Best: ${best.joints} joints. Open its job (the table) for its 3D view and report.`
      : "No joint count found a feasible design."); // prettier-ignore
    if (best) {
      this.best = { objective: best.objective, reachability: best.reachability, x: best.x,
        lengths: best.lengths }; // prettier-ignore
      this.renderNumbers();
    }
  }

  /** A front job's end: the front as a table and a scatter, its knee picked first. */
  _finishFront(job, result) {
    $("#front-view").hidden = false;
    Object.assign(this.job, { front_size: result.front.length, hypervolume: result.hypervolume });
    frontNote($("#front-note"), this.job);
    this._show3d(false, "A front: pick a design in its table or plot for its lengths.");
    const pick = this._drawFront(result);
    if (result.knee != null) pick(result.knee);
  }

  /** A front (a result's, or the one so far) in the table and the scatter; a picked point's
   * lengths, and its design in the 3D view once the front is certified. Returns the pick. */
  _drawFront(result) {
    $("#front-view").hidden = false;
    const first = result.objectives[0];
    return renderFront($("#front-plot"), $("#front-table"), result, (pt) => {
      this.best = { objective: pt.objectives[first.name], reachability: pt.reachability,
        x: pt.x, lengths: pt.lengths }; // prettier-ignore
      this.unit = first.unit;
      this.renderNumbers();
      if (!result.view || !pt.poses) return; // the front so far: no pictures yet
      this._show3d(true);
      this.view3d.setView(pointView(result, pt));
    });
  }

  /** The range job's counts table, or the front's note, as the job stands. */
  _renderKind() {
    const job = this.job;
    if (job?.kind === "counts" && job.counts) {
      $("#counts-view").hidden = false;
      const done = job.counts.filter((c) => FINAL.has(c.state)).length;
      setText($("#counts-note"), `${done} of ${job.counts.length} counts ended`);
      renderCounts($("#counts-table tbody"), job.counts, job.unit, this.summary?.best?.joints ?? null,
        (cid) => this.onOpen(cid)); // prettier-ignore
    } else if (job?.kind === "front") {
      $("#front-view").hidden = false;
      frontNote($("#front-note"), job);
    }
  }

  /** A JobPublic snapshot (with or without history). */
  apply(job) {
    this.job = { ...(this.job || {}), ...job };
    if (job.variables) {
      this.unit = job.unit;
      this.names = job.variables.map((v) => v.name);
      this.bounds = [job.variables.map((v) => v.lower), job.variables.map((v) => v.upper)];
    }
    if (job.history && job.history.length >= this.history.length) this.history = job.history;
    if (job.best) this.best = job.best;
    this._state(job.state);
    this.renderNumbers();
    this._renderKind();
    this._syncRow();
  }

  /** Keep this job's row in the list as fresh as the view. */
  _syncRow() {
    if (!this.job?.id) return;
    const { history: _history, ...summary } = this.job;
    this.onJob({ ...summary, best: this.best?.lengths ? this.best : summary.best });
  }

  /** A job list entry for this job: progress counters and the best so far. */
  merge(job) {
    if (!this.job || FINAL.has(this.job.state)) return;
    this.job.evaluations_done = Math.max(this.job.evaluations_done || 0, job.evaluations_done);
    this.job.evaluations_total = job.evaluations_total;
    this.job.generation = Math.max(this.job.generation || 0, job.generation);
    if (job.best && (!this.best || job.best.objective <= this.best.objective)) this.best = job.best;
    if (job.counts) this.job.counts = job.counts; // a range job's counts, as the list has them
    if (job.front_size != null) this.job.front_size = Math.max(this.job.front_size || 0, job.front_size);
    this.renderNumbers();
    this._renderKind();
  }

  onEvent(ev) {
    if (ev.event === "generation" && typeof ev.data?.front_size === "number") {
      // a front job's generation: its progress and the front's size so far
      if (this.job) {
        this.job.generation = Math.max(this.job.generation || 0, ev.data.generation + 1);
        this.job.evaluations_done = ev.data.evaluations_done;
        Object.assign(this.job, { front_size: ev.data.front_size, hypervolume: ev.data.hypervolume });
        if (this.job.state === "queued") this._state("running");
      }
      this.renderNumbers();
      this._renderKind();
      // the front so far, drawn as it grows (the result's certified front replaces it)
      if (Array.isArray(ev.data.front) && ev.data.objectives && !this.result) {
        this._drawFront({ objectives: ev.data.objectives, front: ev.data.front });
      }
    } else if (ev.event === "count" && this.job) {
      // a range job's count has ended: its row from a fresh snapshot
      const id = this.id;
      api(`/v1/jobs/${encodeURIComponent(id)}`)
        .then((job) => this.id === id && this.apply(job))
        .catch(() => {});
    } else if (ev.event === "generation" && ev.data && typeof ev.data.generation === "number") {
      const rec = ev.data;
      const i = this.history.findIndex((h) => h.generation === rec.generation);
      if (i >= 0) this.history[i] = rec;
      else {
        this.history.push(rec);
        this.history.sort((a, b) => a.generation - b.generation);
      }
      if (this.job) {
        this.job.generation = Math.max(this.job.generation || 0, this.history.length);
        if (this.job.state === "queued") this._state("running");
      }
      if (rec.best_x && typeof rec.best_objective === "number") {
        this.best = {
          objective: rec.best_objective,
          reachability: rec.best_reachability,
          x: rec.best_x,
          lengths:
            this.names.length === rec.best_x.length
              ? Object.fromEntries(this.names.map((n, i) => [n, rec.best_x[i]]))
              : null,
        };
      }
      this.renderNumbers();
    } else if (ev.event === "state" && ev.data?.state) {
      if (this.job) this.job.state = ev.data.state;
      if (ev.data.error && this.job) this.job.error = ev.data.error;
      this._state(ev.data.state);
      this.renderNumbers();
    }
    this._syncRow();
  }

  _state(state) {
    const el = $("#job-state");
    el.dataset.state = state;
    setText(el, state);
    $("#cancel-btn").disabled = FINAL.has(state);
    // a succeeded job's result, or a cancelled run's certified best so far
    const hasResult = state === "succeeded" || (state === "cancelled" && this.result !== null);
    $("#download-json").disabled = !hasResult;
    $("#download-csv").disabled = !this.history?.length;
    for (const sel of ["#download-report", "#download-poses", "#download-step", "#download-stl"]) {
      $(sel).disabled = !hasResult;
    }
  }

  renderNumbers() {
    const job = this.job;
    if (!job) return;
    const gens = Math.max(job.generation || 0, this.history.length);
    setText($("#gen-count"), String(gens));
    setText($("#gen-total"), String(job.generations ?? "–"));
    const done = job.evaluations_done;
    setText($("#evals"), `${done ?? 0} / ${job.evaluations_total ?? 0}`);
    const frac = job.evaluations_total ? (done || 0) / job.evaluations_total : 0;
    $("#progress-bar").style.width = `${Math.min(100, 100 * frac).toFixed(1)}%`;
    const best = this.best;
    setText($("#best-objective"), best ? `${fmt(best.objective)}${this.unit ? ` ${this.unit}` : ""}` : "–");
    setText($("#best-reach"), best ? pct(best.reachability) : "–");
    $("#download-csv").disabled = !this.history.length;
    const err = $("#job-error");
    err.hidden = !job.error;
    if (job.error) setText(err, `Error: ${job.error}`);
    const warnings = $("#job-warnings");
    const said = JSON.stringify(job.warnings || []);
    if (warnings.dataset.said !== said) {
      warnings.dataset.said = said;
      warnings.replaceChildren(
        ...(job.warnings || []).map((w) => Object.assign(document.createElement("li"), { textContent: w })),
      );
      warnings.hidden = !warnings.children.length;
    }
    this.renderLengths();
    this.requestPlot();
  }

  renderLengths() {
    const tbody = $("#lengths-table tbody");
    const best = this.best;
    let rows = [];
    if (best?.lengths) rows = Object.entries(best.lengths);
    else if (best?.x) {
      rows = best.x.map((v, i) => [this.names[i] || `x${i + 1}`, v]);
    }
    // the note follows the state even when the lengths have not changed
    const state = this.job?.state;
    setText(
      $("#lengths-note"),
      !rows.length ? "(no feasible design yet)" : state === "succeeded" ? "" : this._soFar(),
    );
    const key = JSON.stringify(rows) + JSON.stringify(this.bounds);
    if (tbody.dataset.key === key) return;
    tbody.dataset.key = key;
    tbody.replaceChildren(
      ...rows.map(([name, v], i) => {
        const tr = document.createElement("tr");
        const b = this.bounds?.[0]?.[i] !== undefined ? `[${this.bounds[0][i]}, ${this.bounds[1][i]}]` : "";
        for (const [text, cls] of [[name, ""], [fmt(v, 5), "num"], [b, "num"]]) {
          const td = document.createElement("td");
          td.textContent = text;
          if (cls) td.className = cls;
          tr.append(td);
        }
        return tr;
      }),
    );
  }

  /** The result's best.motor_sizing (core/handoff/sizing.py), one row per joint. */
  renderSizing(sizing) {
    const tbody = $("#sizing-table tbody");
    if (!sizing) {
      tbody.replaceChildren();
      return;
    }
    const cert = sizing.certified || {};
    const least = sizing.least_torque || {};
    tbody.replaceChildren(
      ...sizing.joints.map((joint, i) => {
        const tr = document.createElement("tr");
        const cells = [
          [joint, ""],
          [cert.peak?.[i] == null ? "–" : fmt(cert.peak[i], 4), "num"],
          [cert.target?.[i] == null ? "–" : String(cert.target[i]), "num"],
          [least.peak?.[i] == null ? "–" : fmt(least.peak[i], 4), "num"],
          [fmt(sizing.worst_case[i], 4), "num"],
        ];
        for (const [text, cls] of cells) {
          const td = document.createElement("td");
          td.textContent = text;
          if (cls) td.className = cls;
          tr.append(td);
        }
        return tr;
      }),
    );
  }

  _soFar() {
    const r = this.result;
    if (this.job?.state !== "cancelled" || !r) return "(best so far)";
    return `(best so far, certified: cancelled after ${r.generations_done} of ${r.settings.generations} generations)`;
  }

  requestPlot() {
    if (this.plotPending) return;
    this.plotPending = true;
    requestAnimationFrame(() => {
      this.plotPending = false;
      if (!$("#job-view").hidden) drawPlot(this.plot, this.history || [], { unit: this.unit });
    });
  }

  _show3d(on, note = "") {
    $("#view3d").hidden = !on;
    $("#view-legend").hidden = !on;
    $("#view-note").hidden = on;
    setText($("#view-note"), note);
    $("#proj-toggle").disabled = !on;
    $("#view-reset").disabled = !on;
  }

  _error(msg) {
    const el = $("#job-error");
    el.hidden = false;
    setText(el, msg);
  }

  async cancel() {
    const id = this.id;
    if (!id) return;
    $("#cancel-btn").disabled = true;
    try {
      const job = await api(`/v1/jobs/${encodeURIComponent(id)}/cancel`, { method: "POST" });
      if (this.id === id) this.apply(job);
      this.onJob(job);
    } catch (e) {
      if (this.id !== id) return;
      this._error(`Cancel: ${e.message}`);
      $("#cancel-btn").disabled = FINAL.has(this.job?.state);
    }
  }

  async downloadJson() {
    if (!this.id) return;
    try {
      const result =
        this.result || (await api(`/v1/jobs/${encodeURIComponent(this.id)}/result`));
      download("result.json", JSON.stringify(result, null, 1), "application/json");
    } catch (e) {
      this._error(`Download: ${e.message}`);
    }
  }

  /** A job file the server makes (binary CAD too): fetched with the token, saved under the
   * name the server gives. */
  async downloadFile(path) {
    if (!this.id) return;
    try {
      const res = await fetch(`/v1/jobs/${encodeURIComponent(this.id)}/${path}`, {
        headers: { Authorization: `Bearer ${auth.token}` },
        cache: "no-store",
      });
      if (!res.ok) {
        const body = await res.json().catch(() => null);
        throw new Error(body?.detail || `HTTP ${res.status}`);
      }
      const name = /filename="([^"]+)"/.exec(res.headers.get("Content-Disposition") || "");
      download(name ? name[1] : path, await res.blob(), res.headers.get("Content-Type"));
    } catch (e) {
      this._error(`Download: ${e.message}`);
    }
  }

  downloadCsv() {
    const n = this.history.find((h) => h.best_x)?.best_x.length || 0;
    const names = this.names.length === n ? this.names : [];
    download("history.csv", historyCsv(this.history, names), "text/csv");
  }
}
