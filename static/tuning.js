// pamlab panel, Tuning view: set up a grid sweep, an Optuna optimisation or a robust study; follow its
// progress; see the nu, omega and J maps as contour plots (Plotly) like the paper's Fig 5 and the Pareto
// front of a two-objective study; apply the best gains to the live controller, save them as a preset, or store a
// job's best gains per payload as a gain schedule that runs can follow.
// It adds its own view and imports what it uses from the panel's modules (js/). Every string from the
// server goes into markup through esc() (or as textContent).
import { api } from "./js/api.js";
import { loadSchedules } from "./js/runform.js";
import { followCheck } from "./js/schedulecheck.js";
import { pamlab } from "./js/state.js";
import { esc } from "./js/util.js";

const q = (sel, root = document) => root.querySelector(sel);
const num = (v, d = 3) => (v === null || v === undefined || Number.isNaN(v) ? "—" : Number(v).toFixed(d));
const GAIN_DEFAULTS = {
  fuzzy: [["g1", 0.15, 1.05], ["h", 0.2, 2.0]], "ff+fuzzy": [["g1", 0.15, 1.05], ["h", 0.2, 2.0]],
  pid: [["k_p", 0.6, 3.0], ["k_i", 0.5, 5.0]], "ff+pid": [["k_p", 2.0, 8.0], ["k_i", 0.5, 4.0]], ff: [["k_m", 0.0, 2.0], ["", 0, 0]],
  cascade: [["bandwidth_hz", 0.5, 3.0], ["pressure_gain", 5.0, 80.0]],
};
let current = null; // the job shown
let poll = null;

const view = document.createElement("section");
view.id = "tuning";
view.className = "view";
view.hidden = true;
view.innerHTML = `
<div class="columns">
  <div class="left">
    <div class="card">
      <h3>Tuning job</h3>
      <form id="tune-form">
        <label>Kind <select name="kind" data-testid="tune-kind">
          <option value="grid">grid sweep</option><option value="optuna">Optuna optimisation</option>
          <option value="robust">robust (payloads × plant draws)</option></select></label>
        <label>Controller <select name="controller" data-testid="tune-controller">
          <option>fuzzy</option><option>pid</option><option>ff+fuzzy</option><option>ff+pid</option><option>ff</option><option>cascade</option></select></label>
        <div class="hint">gain, low, high, points (a blank gain is not tuned)</div>
        <div class="inline"><input name="g0" size="8"> <input name="lo0" type="number" step="any" size="5">
          <input name="hi0" type="number" step="any" size="5"> <input name="n0" type="number" min="1" max="201" value="11" size="3"></div>
        <div class="inline"><input name="g1" size="8"> <input name="lo1" type="number" step="any" size="5">
          <input name="hi1" type="number" step="any" size="5"> <input name="n1" type="number" min="1" max="201" value="11" size="3"></div>
        <label>Fixed gains <input name="fixed" value="g2=0.6" title="NAME=VALUE, comma separated"></label>
        <label>Payloads [kg] <input name="payloads" value="23" data-testid="tune-payloads"></label>
        <label>Plant <select name="plant"><option>paper-sim</option><option>rig-like</option></select></label>
        <div class="inline">
          <label>trials <input name="trials" type="number" value="60" min="1" max="5000" size="4"></label>
          <label>objective <select name="objective"><option value="j">J</option><option value="nu_omega">ν and ω (Pareto)</option></select></label>
          <label>draws <input name="draws" type="number" value="20" min="1" max="2000" size="4"></label>
        </div>
        <div class="buttons"><button type="submit" data-testid="tune-start" data-needs="operator">Start</button>
          <button type="button" id="tune-cancel" disabled>Cancel</button></div>
        <p id="tune-error" class="error" data-testid="tune-error"></p>
      </form>
    </div>
    <div class="card">
      <h3>Progress</h3>
      <progress id="tune-bar" max="1" value="0" style="width:100%"></progress>
      <div id="tune-progress" class="hint" data-testid="tune-progress">no job</div>
    </div>
    <div class="card">
      <h3>Best gains</h3>
      <table id="tune-best" data-testid="tune-best"></table>
      <div class="buttons">
        <button type="button" id="tune-apply" data-testid="tune-apply" disabled>Apply best J to the controller</button>
        <button type="button" id="tune-preset" disabled>Save as preset</button>
      </div>
      <div id="tune-confirm" class="confirm" data-testid="tune-confirm" hidden>
        <span id="tune-confirm-text" data-testid="tune-confirm-text"></span>
        <div class="buttons"><button type="button" id="tune-confirm-yes" data-testid="tune-confirm-yes">Switch and apply</button>
          <button type="button" id="tune-confirm-no" data-testid="tune-confirm-no">Cancel</button></div>
      </div>
      <p id="tune-applied" class="hint" data-testid="tune-applied"></p>
      <div class="buttons">
        <input id="tune-schedule-name" data-testid="tune-schedule-name" data-needs="operator" placeholder="schedule name" maxlength="64">
        <button type="button" id="tune-schedule" data-testid="tune-schedule" disabled>Save as schedule</button>
        <label class="check" title="where the check (0-45 kg by 1 kg) finds the schedule worse than the best fixed gains, add a knot there until it is worse nowhere; else the check only says where it loses">
          <input type="checkbox" id="tune-add-knots" data-testid="tune-add-knots" data-needs="operator"> add knots where it loses to fixed gains</label>
      </div>
      <p id="tune-schedule-result" class="hint" data-testid="tune-schedule-result"></p>
      <div id="tune-schedule-check" data-testid="tune-schedule-check" hidden>
        <p id="tune-schedule-check-text" class="hint" data-testid="tune-schedule-check-text"></p>
        <div class="table-scroll"><table id="tune-schedule-losses" class="gains-table" data-testid="tune-schedule-losses"></table></div>
      </div>
    </div>
    <div class="card"><h3>Jobs</h3><table id="tune-jobs"></table></div>
  </div>
  <div class="right">
    <div class="card"><h3 id="tune-title">Maps</h3>
      <div id="tune-maps" class="tune-maps">
        <div id="map-nu" class="plot"></div><div id="map-omega" class="plot"></div><div id="map-j" class="plot"></div>
      </div>
      <div id="tune-pareto" class="plot"></div>
    </div>
    <div class="card"><h3>Time responses of the best gains (measured angle)</h3>
      <div id="tune-responses" class="plot" data-testid="tune-responses"></div>
    </div>
  </div>
</div>`;
document.body.appendChild(view);

// the tab is in index.html, before Sign out; the panel's tab switching shows this view
q("[data-testid=tab-tuning]").addEventListener("click", loadJobs);

const form = q("#tune-form");
function fillGains() {
  const rows = GAIN_DEFAULTS[form.controller.value] || [];
  rows.forEach(([name, lo, hi], i) => {
    form[`g${i}`].value = name; form[`lo${i}`].value = name ? lo : ""; form[`hi${i}`].value = name ? hi : "";
  });
  form.fixed.value = form.controller.value.includes("fuzzy") ? "g2=0.6" : "";
}
form.controller.addEventListener("change", fillGains);
fillGains();

function spec() {
  const gains = [0, 1].filter((i) => form[`g${i}`].value.trim()).map((i) => ({
    name: form[`g${i}`].value.trim(), low: Number(form[`lo${i}`].value), high: Number(form[`hi${i}`].value),
    points: Number(form[`n${i}`].value),
  }));
  const fixed = Object.fromEntries(form.fixed.value.split(",").map((s) => s.trim()).filter(Boolean)
    .map((s) => { const [k, v] = s.split("="); return [k.trim(), Number(v)]; }));
  return {
    kind: form.kind.value, controller: form.controller.value, gains, fixed_gains: fixed,
    payloads_kg: form.payloads.value.split(",").map((s) => Number(s.trim())).filter((x) => !Number.isNaN(x)),
    plant: form.plant.value, trials: Number(form.trials.value), objective: form.objective.value,
    draws: Number(form.draws.value),
  };
}

form.addEventListener("submit", async (ev) => {
  ev.preventDefault();
  q("#tune-error").textContent = "";
  try {
    const job = await api("/api/tuning", { method: "POST", body: spec() });
    follow(job);
  } catch (err) {
    q("#tune-error").textContent = err.message;
  }
});

q("#tune-cancel").addEventListener("click", async () => {
  if (current) {
    try { await api(`/api/tuning/${current.id}/cancel`, { method: "POST" }); } catch (err) { q("#tune-error").textContent = err.message; }
  }
});

function follow(job) {
  current = job;
  showProgress(job);
  clearInterval(poll);
  poll = setInterval(async () => {
    try {
      const j = await api(`/api/tuning/${current.id}`);
      current = j;
      showProgress(j);
      if (!["queued", "running"].includes(j.status)) {
        clearInterval(poll);
        showResult(j);
        loadJobs();
      }
    } catch (err) { q("#tune-error").textContent = err.message; }
  }, 300);
}

function showProgress(job) {
  const p = job.progress;
  q("#tune-bar").max = p.points_total || 1;
  q("#tune-bar").value = p.points_done;
  const rate = p.rate_points_s ? `${num(p.rate_points_s, 1)} points/s` : "";
  const eta = p.eta_s !== null && p.eta_s !== undefined ? `, ${num(p.eta_s, 1)} s left` : "";
  q("#tune-progress").textContent = `job ${job.id} ${job.status}: ${p.points_done} / ${p.points_total} points ${rate}${eta}`;
  const operator = pamlab.user && ["operator", "admin"].includes(pamlab.user.role);
  q("#tune-cancel").disabled = !operator || !["queued", "running"].includes(job.status);
  scheduleButton(job);
}

// a schedule from a job: its best gains at each of its payloads (grid: J's optimum, robust: mean J's)
const SCHEDULE_METRIC = { grid: "j", robust: "mean_j" };
function scheduleButton(job) {
  const b = q("#tune-schedule");
  const out = q("#tune-schedule-result");
  if (out.dataset.job && out.dataset.job !== String(job.id)) { out.textContent = ""; delete out.dataset.job; }
  const operator = pamlab.user && ["operator", "admin"].includes(pamlab.user.role);
  const payloads = (job.spec && job.spec.payloads_kg) || [];
  let why = "";
  if (!operator) why = "viewer accounts may watch and press STOP only";
  else if (job.status !== "completed") why = `job ${job.id} is ${job.status}: a schedule comes from a completed job`;
  else if (payloads.length < 2) why = "a schedule needs a job at more than one payload";
  else if (!(job.kind in SCHEDULE_METRIC)) why = "an Optuna job has one optimum over its payloads, not one per payload";
  b.disabled = Boolean(why);
  b.title = why || `store job ${job.id}'s best gains at ${payloads.join(", ")} kg as a new version of the named schedule`;
}

function contour(el, title, x, y, z, xName, yName, best) {
  // Plotly's contour takes z[row = y][col = x]; the job's maps are [x index][y index]
  const zt = y.map((_, k) => x.map((__, i) => z[i][k]));
  const traces = [{ type: "contour", x, y, z: zt, colorscale: "Viridis", contours: { coloring: "heatmap" }, colorbar: { thickness: 10 } }];
  if (best) traces.push({ type: "scatter", mode: "markers", x: [best[xName]], y: [best[yName]], marker: { color: "red", size: 10, symbol: "x" }, name: "optimum", showlegend: false });
  Plotly.newPlot(el, traces, { title: { text: title, font: { size: 13 } }, margin: { l: 45, r: 10, t: 30, b: 40 }, height: 300,
    xaxis: { title: { text: xName } }, yaxis: { title: { text: yName } } }, { displayModeBar: false, responsive: true });
}

function bestGains(job) {
  const r = job.result;
  if (!r) return null;
  if (r.kind === "grid") return r.best_over_payloads.gains;
  if (r.kind === "robust") return r.best_mean.gains;
  if (r.best) return r.best.gains;
  return r.pareto && r.pareto.length ? r.pareto[Math.floor(r.pareto.length / 2)].gains : null;
}

function showResult(job) {
  const r = job.result;
  const table = q("#tune-best");
  ["map-nu", "map-omega", "map-j", "tune-pareto"].forEach((id) => { const el = q(`#${id}`); if (window.Plotly) Plotly.purge(el); el.innerHTML = ""; });
  if (!r) { table.innerHTML = `<tr><td>${esc(job.status)}${job.status_reason ? ": " + esc(job.status_reason) : ""}</td></tr>`; return; }
  const names = Object.keys(r.axes || (r.trials && r.trials[0] ? r.trials[0].gains : {}));
  if (r.kind === "grid") {
    const first = r.per_payload[0];
    const [xName, yName] = names;
    q("#tune-title").textContent = `Maps at ${first.payload_kg} kg (${job.controller}, job ${job.id})`;
    if (yName) {
      const x = r.axes[xName], y = r.axes[yName];
      contour(q("#map-nu"), "ν (error)", x, y, first.maps.nu, xName, yName, first.best.nu.gains);
      contour(q("#map-omega"), "ω (smoothness)", x, y, first.maps.omega, xName, yName, first.best.omega.gains);
      contour(q("#map-j"), "J (combined)", x, y, first.maps.j, xName, yName, first.best.j.gains);
    } else {
      const x = r.axes[xName];
      ["nu", "omega", "j"].forEach((m) => Plotly.newPlot(q(`#map-${m}`), [{ x, y: first.maps[m], type: "scatter" }],
        { title: { text: m }, height: 300, margin: { l: 45, r: 10, t: 30, b: 40 }, xaxis: { title: { text: xName } } }, { displayModeBar: false }));
    }
    table.innerHTML = "<tr><th>payload</th><th>best ν</th><th>best ω</th><th>best J</th></tr>" + r.per_payload.map((p) =>
      `<tr><td>${esc(p.payload_kg)} kg</td>${["nu", "omega", "j"].map((m) => `<td>${Object.entries(p.best[m].gains).map(([k, v]) => `${esc(k)} ${num(v)}`).join(", ")}</td>`).join("")}</tr>`).join("") +
      `<tr><td>all</td><td colspan="3">best mean J: ${Object.entries(r.best_over_payloads.gains).map(([k, v]) => `${esc(k)} ${num(v)}`).join(", ")}</td></tr>`;
  } else if (r.kind === "robust") {
    q("#tune-title").textContent = `Robust study (job ${job.id}): mean J and worst-case J per candidate`;
    Plotly.newPlot(q("#tune-pareto"), [{ type: "scatter", mode: "markers", x: r.candidates.map((c) => c.mean_j), y: r.candidates.map((c) => c.worst_j),
      text: r.candidates.map((c) => JSON.stringify(c.gains)), marker: { size: 9 } }],
    { height: 320, xaxis: { title: { text: "mean J" } }, yaxis: { title: { text: "worst J" } }, margin: { t: 10 } }, { displayModeBar: false });
    table.innerHTML = `<tr><td>best mean J</td><td>${esc(JSON.stringify(r.best_mean.gains))} (${num(r.best_mean.value)})</td></tr>` +
      `<tr><td>best worst case</td><td>${esc(JSON.stringify(r.best_worst_case.gains))} (${num(r.best_worst_case.value)})</td></tr>`;
  } else {
    q("#tune-title").textContent = `Optuna study ${r.study_name}: ${r.trials.length} trials`;
    const front = new Set((r.pareto || []).map((t) => t.trial));
    Plotly.newPlot(q("#tune-pareto"), [
      { type: "scatter", mode: "markers", name: "trials", x: r.trials.map((t) => t.nu_norm), y: r.trials.map((t) => t.omega_norm), marker: { color: "#99a", size: 7 } },
      { type: "scatter", mode: "lines+markers", name: "Pareto front", x: (r.pareto || []).map((t) => t.nu_norm), y: (r.pareto || []).map((t) => t.omega_norm), marker: { color: "red", size: 9 } },
    ], { height: 340, xaxis: { title: { text: "ν / ν_ref" } }, yaxis: { title: { text: "ω / ω_ref" } }, margin: { t: 10 } }, { displayModeBar: false });
    table.innerHTML = r.best ? `<tr><td>best J</td><td>${esc(JSON.stringify(r.best.gains))} (${num(r.best.j)})</td></tr>` :
      `<tr><td>Pareto front</td><td>${front.size} trials</td></tr>`;
  }
  showResponses(job);
  const best = bestGains(job);
  const operator = pamlab.user && ["operator", "admin"].includes(pamlab.user.role);
  q("#tune-apply").disabled = !best || !operator;
  q("#tune-preset").disabled = !best || !operator;
}

async function showResponses(job) {
  const el = q("#tune-responses");
  if (window.Plotly) Plotly.purge(el);
  el.innerHTML = "";
  try {
    const r = await api(`/api/tuning/${job.id}/responses`);
    const traces = [{ x: r.t, y: r.theta_desired_deg, name: "desired", line: { color: "#000", dash: "dot" } }]
      .concat(Object.entries(r.series).map(([label, y]) => ({ x: r.t, y, name: label })));
    Plotly.newPlot(el, traces, { height: 300, margin: { l: 45, r: 10, t: 10, b: 40 }, xaxis: { title: { text: "time [s]" } },
      yaxis: { title: { text: `angle [deg] at ${r.payload_kg} kg` } }, legend: { orientation: "h" } }, { displayModeBar: false, responsive: true });
  } catch (err) { el.textContent = err.message; }
}

const gainList = (gains) => Object.entries(gains).map(([k, v]) => `${k} ${num(v)}`).join(", ");
let switching = null; // {from, to, gains} while a controller switch waits for the operator's yes

// The same controller: a gain change. Another one: a switch of the live controller, which is said and asked
// first (both audited).
q("#tune-apply").addEventListener("click", async () => {
  if (!current) return;
  const gains = { ...(current.spec.fixed_gains || {}), ...bestGains(current) };
  try {
    const status = await api("/api/status");
    if (status.controller !== current.controller) {
      switching = { from: status.controller, to: current.controller, gains };
      q("#tune-confirm-text").textContent = `This switches the live controller from ${status.controller} to ` +
        `${current.controller}, with ${gainList(gains)}.`;
      q("#tune-confirm").hidden = false;
      q("#tune-applied").textContent = "";
      return;
    }
    const ack = await api("/api/controller/gains", { method: "PATCH", body: { gains } });
    q("#tune-applied").textContent = `applied to ${current.controller} at tick ${ack.tick} (seq ${ack.seq}): ${gainList(gains)}`;
  } catch (err) { q("#tune-applied").textContent = err.message; }
});
q("#tune-confirm-yes").addEventListener("click", async () => {
  const sw = switching;
  q("#tune-confirm").hidden = true;
  switching = null;
  if (!sw) return;
  try {
    const ack = await api("/api/controller", { method: "PUT", body: { controller: sw.to, gains: sw.gains } });
    q("#tune-applied").textContent = `switched the live controller from ${sw.from} to ${sw.to} at tick ${ack.tick} ` +
      `(seq ${ack.seq}), with ${gainList(sw.gains)}`;
  } catch (err) { q("#tune-applied").textContent = err.message; }
});
q("#tune-confirm-no").addEventListener("click", () => {
  q("#tune-confirm").hidden = true;
  q("#tune-applied").textContent = switching ? `not applied: the live controller stays ${switching.from}` : "";
  switching = null;
});

q("#tune-preset").addEventListener("click", async () => {
  if (!current) return;
  const name = prompt("Preset name", `tuned-${current.controller}-${current.id}`);
  if (!name) return;
  try {
    await api("/api/presets", { method: "PUT", body: { name, controller: current.controller, gains: { ...(current.spec.fixed_gains || {}), ...bestGains(current) } } });
    q("#tune-applied").textContent = `saved as preset ${name}`;
  } catch (err) { q("#tune-applied").textContent = err.message; }
});

q("#tune-schedule").addEventListener("click", async () => {
  if (!current) return;
  const out = q("#tune-schedule-result");
  out.dataset.job = String(current.id);
  const name = q("#tune-schedule-name").value.trim();
  try {
    const s = await api("/api/tuning/schedules", {
      method: "POST", body: { name, from_job: current.id, metric: SCHEDULE_METRIC[current.kind], add_knots: q("#tune-add-knots").checked },
    });
    out.className = "ok-text";
    out.textContent = `stored as schedule “${s.name}” v${s.version}: ${s.controller} at ${s.payloads_kg.map((m) => num(m, 1)).join(", ")} kg (from job ${s.source_job_id})`;
    loadSchedules(); // the run form offers it at once
    q("#tune-schedule-check").dataset.id = String(s.id);
    followCheck(s).catch((err) => { q("#tune-schedule-check-text").textContent = `check: ${err.message}`; });
  } catch (err) {
    out.className = "error";
    out.textContent = err.message;
  }
});

async function loadJobs() {
  try {
    const list = await api("/api/tuning?limit=10");
    q("#tune-jobs").innerHTML = "<tr><th>#</th><th>kind</th><th>controller</th><th>status</th><th>points</th></tr>" + list.jobs.map((j) =>
      `<tr data-job="${esc(j.id)}" style="cursor:pointer"><td>${esc(j.id)}</td><td>${esc(j.kind)}</td><td>${esc(j.controller)}</td><td>${esc(j.status)}</td><td>${esc(j.progress.points_done)}/${esc(j.progress.points_total)}</td></tr>`).join("");
    q("#tune-jobs").querySelectorAll("tr[data-job]").forEach((tr) => tr.addEventListener("click", async () => {
      const job = await api(`/api/tuning/${tr.dataset.job}`);
      if (["queued", "running"].includes(job.status)) follow(job); else { current = job; showProgress(job); showResult(job); }
    }));
    // a job still running (e.g. after a reload) is followed again
    const live = list.jobs.find((j) => ["queued", "running"].includes(j.status));
    if (live && (!current || current.id !== live.id)) follow(live);
  } catch (err) { q("#tune-error").textContent = err.message; }
}
