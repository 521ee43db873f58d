// The crdesign web client: sign-in, the new-job form, the job list and the job view.

import { api, ApiError, auth, FINAL, loadMeta, onUnauthorized, streamEvents } from "./api.js";
import { compareNote, renderCompare } from "./compare.js";
import { JobForm } from "./form.js";
import { frontNote, renderCounts, renderFront } from "./kinds.js";
import { drawPlot } from "./plot.js";
import { $, download, fmt, historyCsv, pct, setText, sleep } from "./util.js";
import { View3D } from "./view3d.js";

const LIST_EVERY_MS = 2000;
const POLL_EVERY_MS = 2000;
const STREAM_RETRIES = 3;
function showStatus(msg) {
  const el = $("#status");
  el.textContent = msg || "";
  el.hidden = !msg;
}

// ---------------------------------------------------------------------------- sign-in

const session = {
  listTimer: null,
  async signIn(token, { fromStorage = false } = {}) {
    const err = $("#login-error");
    err.hidden = true;
    $("#login-btn").disabled = true;
    try {
      const list = await api("/v1/jobs", { token });
      await loadMeta(token);
      auth.set(token);
      enterApp(list);
    } catch (e) {
      if (e instanceof ApiError && e.status === 401) {
        auth.clear();
        showLogin(
          fromStorage
            ? "API key refused: the stored key is no longer accepted; sign in again."
            : `API key refused (${e.message}).`,
        );
      } else {
        showLogin(`Cannot sign in: ${e.message}`);
      }
    } finally {
      $("#login-btn").disabled = false;
    }
  },
  signOut(message) {
    auth.clear();
    clearInterval(this.listTimer);
    this.listTimer = null;
    jobView.close();
    showLogin(message);
  },
};

function showLogin(message) {
  $("#app").hidden = true;
  $("#session").hidden = true;
  $("#login").hidden = false;
  const err = $("#login-error");
  err.textContent = message || "";
  err.hidden = !message;
  $("#api-key").focus();
}

let form = null;

function enterApp(list) {
  $("#login").hidden = true;
  $("#app").hidden = false;
  $("#session").hidden = false;
  $("#api-key").value = "";
  setText($("#session-label"), `signed in · key …${auth.token.slice(-4)}`);
  showStatus("");
  if (!form) {
    form = new JobForm($("#job-form"), {
      onSubmitted: (job) => {
        jobList.upsert(job);
        openJob(job.id);
      },
    });
    form.loadBuiltins();
  }
  jobList.render(list);
  clearInterval(session.listTimer);
  session.listTimer = setInterval(() => jobList.refresh(), LIST_EVERY_MS);
  const fromHash = /^#job=([\w-]+)$/.exec(location.hash);
  if (fromHash && !jobView.id) openJob(fromHash[1]);
}

onUnauthorized(() => session.signOut("API key refused: the server no longer accepts it."));

// ---------------------------------------------------------------------------- job list

const jobList = {
  rows: new Map(),
  jobs: new Map(),
  busy: false,

  async refresh() {
    if (this.busy || document.visibilityState === "hidden" || !auth.token) return;
    this.busy = true;
    try {
      this.render(await api("/v1/jobs"));
      showStatus("");
    } catch (e) {
      if (!(e instanceof ApiError && e.status === 401)) showStatus(`Job list: ${e.message}`);
    } finally {
      this.busy = false;
    }
  },

  render(list) {
    const tbody = $("#jobs-table tbody");
    const seen = new Set();
    let before = null;
    for (const job of [...list.data].reverse()) {
      // newest first: insert from the oldest upwards
      seen.add(job.id);
      const tr = this._row(job);
      if (tr.parentNode !== tbody || tr.nextSibling !== before) tbody.insertBefore(tr, before);
      before = tr;
      this.jobs.set(job.id, job);
      if (job.id === jobView.id) jobView.merge(job);
    }
    for (const [id, tr] of this.rows) {
      if (!seen.has(id)) {
        tr.remove();
        this.rows.delete(id);
        this.jobs.delete(id);
      }
    }
    this._count();
    this.select(jobView.id);
  },

  upsert(job) {
    this.jobs.set(job.id, job);
    const tbody = $("#jobs-table tbody");
    const tr = this._row(job);
    if (!tr.parentNode) tbody.prepend(tr);
    this._count();
  },

  /** The heading counts the rows the list shows. */
  _count() {
    setText($("#jobs-count"), `(${this.rows.size})`);
    $("#jobs-empty").hidden = this.rows.size > 0;
    compare.update();
  },

  _row(job) {
    let tr = this.rows.get(job.id);
    if (!tr) {
      tr = document.createElement("tr");
      tr.dataset.jobId = job.id;
      tr.innerHTML =
        '<td class="pick"><input type="checkbox" class="compare-pick"></td>' +
        '<td class="id"></td><td class="created"></td><td><span class="state"></span></td>' +
        '<td class="progress-cell"><span class="ptext"></span><div class="bar"><div></div></div></td>' +
        '<td class="best"></td>';
      tr.tabIndex = 0;
      const box = tr.querySelector(".compare-pick");
      box.addEventListener("click", (e) => e.stopPropagation());
      box.addEventListener("change", () => compare.update());
      tr.addEventListener("click", () => openJob(job.id));
      tr.addEventListener("keydown", (e) => {
        if (e.key === "Enter" || e.key === " ") {
          e.preventDefault();
          openJob(job.id);
        }
      });
      this.rows.set(job.id, tr);
    }
    tr.dataset.state = job.state;
    // only succeeded runs (one best design each) compare
    const box = tr.querySelector(".compare-pick");
    box.disabled = !(job.state === "succeeded" && (job.kind || "run") === "run");
    if (box.disabled) box.checked = false;
    box.title = box.disabled ? "only succeeded runs compare" : "compare this job";
    setText(tr.querySelector(".id"), job.id.slice(0, 8));
    tr.querySelector(".id").title = job.id;
    setText(tr.querySelector(".created"), new Date(job.created_at).toLocaleString());
    const st = tr.querySelector(".state");
    st.dataset.state = job.state;
    setText(st, job.state);
    setText(
      tr.querySelector(".ptext"),
      `gen ${job.generation}/${job.generations} · ${job.evaluations_done}/${job.evaluations_total} evals`,
    );
    const frac = job.evaluations_total ? job.evaluations_done / job.evaluations_total : 0;
    tr.querySelector(".bar > div").style.width = `${Math.min(100, 100 * frac).toFixed(1)}%`;
    const unit = job.unit || "";
    setText(
      tr.querySelector(".best"),
      job.best ? `${fmt(job.best.objective)}${unit ? ` ${unit}` : ""} (${pct(job.best.reachability)})` : "–",
    );
    return tr;
  },

  select(id) {
    for (const [jid, tr] of this.rows) tr.classList.toggle("selected", jid === id);
  },
};

// ---------------------------------------------------------------------------- compare

const compare = {
  picked() {
    return [...jobList.rows]
      .filter(([, tr]) => tr.querySelector(".compare-pick").checked)
      .map(([id]) => id);
  },

  update() {
    const n = this.picked().length;
    const btn = $("#compare-btn");
    btn.disabled = n < 2 || n > 8;
    setText(btn, n ? `Compare ${n}` : "Compare");
  },

  async show() {
    const ids = this.picked();
    const view = $("#compare-view");
    const err = $("#compare-error");
    err.hidden = true;
    try {
      const body = await api(`/v1/compare?${ids.map((id) => `job=${encodeURIComponent(id)}`).join("&")}`);
      renderCompare($("#compare-plot"), $("#compare-table"), body);
      compareNote($("#compare-note"), body);
    } catch (e) {
      err.textContent = `Compare: ${e.message}`;
      err.hidden = false;
    }
    view.hidden = false;
    view.scrollIntoView({ block: "nearest" });
  },
};

$("#compare-btn").addEventListener("click", () => compare.show());
$("#compare-close").addEventListener("click", () => {
  $("#compare-view").hidden = true;
});

// ---------------------------------------------------------------------------- job view

class JobView {
  constructor() {
    this.id = null;
    this.ctrl = null;
    this.view3d = new View3D($("#view3d"));
    this.plot = $("#plot");
    new ResizeObserver(() => this.requestPlot()).observe(this.plot);
    $("#cancel-btn").addEventListener("click", () => this.cancel());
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
    if (job.state !== "succeeded") {
      this._show3d(false, `No design to show: the job ${job.state}.`);
      return;
    }
    setText($("#view-note"), "loading the result…");
    const result = await api(`/v1/jobs/${encodeURIComponent(id)}/result`, { signal });
    if (!this.alive(id, signal)) return;
    this.result = result;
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

  /** A front job's end: the front as a table and a scatter; a picked point's lengths. */
  _finishFront(job, result) {
    $("#front-view").hidden = false;
    this.job.front_size = result.front.length;
    frontNote($("#front-note"), this.job);
    this._show3d(false, "A front: pick a design in its table or plot for its lengths.");
    this._drawFront(result);
  }

  /** A front (a result's, or the one so far) in the table and the scatter. */
  _drawFront(result) {
    $("#front-view").hidden = false;
    const first = result.objectives[0];
    renderFront($("#front-plot"), $("#front-table"), result, (pt) => {
      this.best = { objective: pt.objectives[first.name], reachability: pt.reachability,
        x: pt.x, lengths: pt.lengths }; // prettier-ignore
      this.unit = first.unit;
      this.renderNumbers();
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
        (cid) => openJob(cid)); // prettier-ignore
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
    jobList.upsert({ ...summary, best: this.best?.lengths ? this.best : summary.best });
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
        this.job.front_size = ev.data.front_size;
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
    $("#download-json").disabled = state !== "succeeded";
    $("#download-csv").disabled = !this.history?.length;
    for (const sel of ["#download-report", "#download-poses", "#download-step", "#download-stl"]) {
      $(sel).disabled = state !== "succeeded";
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
      !rows.length ? "(no feasible design yet)" : state === "succeeded" ? "" : "(best so far)",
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
      jobList.upsert(job);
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

const jobView = new JobView();

function openJob(id) {
  if (jobView.id !== id) jobView.open(id);
  jobList.select(id);
  if (location.hash !== `#job=${id}`) history.replaceState(null, "", `#job=${id}`);
}

// ---------------------------------------------------------------------------- start

$("#login-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const key = $("#api-key").value.trim();
  if (!key) {
    showLogin("Enter an API key.");
    return;
  }
  session.signIn(key);
});
$("#logout-btn").addEventListener("click", () => session.signOut(""));
document.addEventListener("visibilitychange", () => {
  if (document.visibilityState === "visible" && auth.token) jobList.refresh();
});

if (auth.token) session.signIn(auth.token, { fromStorage: true });
else showLogin("");
