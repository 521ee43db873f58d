// The crdesign web client: sign-in, the new-job form, the job list and the job view.

import { api, ApiError, auth, loadMeta, onUnauthorized } from "./api.js";
import { compareNote, renderCompare } from "./compare.js";
import { JobForm } from "./form.js";
import { JobView } from "./jobview.js";
import { $, fmt, pct, setText } from "./util.js";

const LIST_EVERY_MS = 2000;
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

const jobView = new JobView({ onJob: (job) => jobList.upsert(job), onOpen: (id) => openJob(id) });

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
