// Run history: the list, a run's page (plots, metrics, events, exports) and the overlay of runs.
import { api, note } from "./api.js";
import { phasesOf, sinceLift } from "./live.js";
import { makePlot, span, symmetric } from "./plots.js";
import { LATCHED, MARKED_EVENTS, pamlab } from "./state.js";
import { showReplayForm } from "./replay.js";
import { showTwin } from "./twin.js";
import { $, $$, METRICS, esc, fmt, gainText, metricHead } from "./util.js";

// ---------------------------------------------------------------- history
// A run whose twin residual (GET /api/runs: twin_residual_deg) is over this stands out as drifting: an identified
// model must replay a held-out run within 0.5° RMS (issue 21's bound), so twice that on a run
// the model was not fitted to is the rig no longer being the arm the model describes, not the fit's own error.
export const DRIFT_DEG = 1.0;
export function residualCell(r) {
  const v = r.twin_residual_deg;
  if (v === null || v === undefined || !Number.isFinite(v)) return `<span data-testid="twin-residual-${r.id}">—</span>`;
  const drifting = v > DRIFT_DEG;
  return `<span data-testid="twin-residual-${r.id}" class="${drifting ? "drifting" : ""}"` +
    (drifting ? ` title="over ${DRIFT_DEG}°: the rig has drifted from its model"` : "") + `>${fmt(v, 2)}</span>`;
}

export let runsCache = [];
export let sortKey = "id";
export let sortDir = -1;

export const RUN_COLUMNS = [
  ["id", "#", "num", (r) => r.id],
  ["created_at", "started", "text", (r) => esc((r.started_at || r.created_at || "").replace("T", " ").slice(0, 19))],
  ["controller", "controller", "text", (r) => esc(r.controller)],
  ["payload_kg", "payload [kg]", "num", (r) => fmt(r.payload_kg, 1)],
  ["status", "status", "text", (r) => esc(r.status)],
  ["nu", null, "num", (r) => fmt(metricOf(r, "nu"), METRICS.nu.digits)],
  ["omega", null, "num", (r) => fmt(metricOf(r, "omega"), METRICS.omega.digits)],
  ["rms_error_deg", null, "num", (r) => fmt(metricOf(r, "rms_error_deg"), 2)],
  ["max_error_deg", null, "num", (r) => fmt(metricOf(r, "max_error_deg"), 2)],
  ["lag_s", null, "num", (r) => fmt(metricOf(r, "lag_s"), 2)],
  ["twin_residual_deg", "twin [°]", "num", residualCell],
  ["operator", "operator", "text", (r) => esc(r.operator)],
];
const RUN_HEAD_TITLES = {
  twin_residual_deg: `the twin's residual: RMS of the model's replay of the run's valve commands against the measured ` +
    `angle; over ${DRIFT_DEG}° (twice the 0.5° a fitted model must reach on a held-out run) the rig has drifted from its model`,
};
$("#runs thead").innerHTML = `<tr><th class="pick"></th>${RUN_COLUMNS.map(([key, label, cls]) =>
  (label ? `<th class="${cls}" data-sort="${key}" title="${esc(RUN_HEAD_TITLES[key] || "")}">${label}</th>` : metricHead(key))).join("")}</tr>`;

export async function loadRuns() {
  const f = new FormData($("#filters"));
  const q = new URLSearchParams({ limit: "200" });
  for (const [k, v] of f.entries()) if (v !== "") q.set(k, v);
  const list = await api(`/api/runs?${q}`);
  runsCache = list.items;
  renderRuns();
}

export function metricOf(run, key) {
  if (run.metrics && key in run.metrics) return run.metrics[key];
  return run[key];
}

export function renderRuns() {
  const rows = [...runsCache].sort((a, b) => {
    const x = metricOf(a, sortKey), y = metricOf(b, sortKey);
    return (x > y ? 1 : x < y ? -1 : 0) * sortDir;
  });
  $("#runs tbody").innerHTML = rows.map((r) => `<tr data-id="${r.id}" class="${r.twin_residual_deg > DRIFT_DEG ? "drifting" : ""}"><td class="pick"><input type="checkbox" class="pick" data-id="${r.id}"></td>` +
    RUN_COLUMNS.map(([, , cls, cell]) => `<td class="${cls}">${cell(r)}</td>`).join("") + "</tr>").join("");
}

$("#runs thead").addEventListener("click", (ev) => {
  const key = ev.target.closest("th")?.dataset.sort;
  if (!key) return;
  sortDir = key === sortKey ? -sortDir : 1;
  sortKey = key;
  renderRuns();
});
$("#runs tbody").addEventListener("click", (ev) => {
  if (ev.target.classList.contains("pick")) return;
  const tr = ev.target.closest("tr");
  if (tr) openRun(Number(tr.dataset.id));
});
$("#filters").addEventListener("submit", (ev) => { ev.preventDefault(); loadRuns(); });

export function eventKind(e) {
  if (e.kind === "state") return e.data.new;
  return e.kind.replace(/_/g, " ");
}

export function eventLabel(e) {
  const d = e.data || {};
  const by = e.actor ? ` (${e.actor})` : "";
  if (e.kind === "gain_change") {
    return Object.entries(d.changes || {}).map(([k, c]) => `${k} ${gainText(c.old)}→${gainText(c.new)}`).join(", ") + by;
  }
  if (e.kind === "state") return `${d.old ?? ""}→${d.new}: ${d.reason || ""}${(d.reason || "").includes(`by ${e.actor}`) ? "" : by}`;
  if (e.kind === "run_ended") return `${d.status}: ${d.reason}${by}`;
  if (e.kind === "run_started") return `${d.controller ?? ""}${by}`;
  if (e.kind === "payload_change") return `${d.old_kg}→${d.new_kg} kg over ${d.ramp_s} s${by}`;
  if (e.kind === "controller_switched") return `${d.old?.controller ?? ""}→${d.new?.controller ?? ""}${by}`;
  if (e.kind === "control_lost" || e.kind === "control_restarted") return `${d.reason || ""}${by}`;
  // the loop's own records of a schedule and of the estimate (the run record itself names neither)
  const gainList = (g) => Object.entries(g || {}).map(([k, v]) => `${k} ${gainText(v)}`).join(", ");
  if (e.kind === "schedule_move") return `toward the gains for ${fmt(d.payload_kg, 1)} kg: ${gainList(d.target)}`;
  if (e.kind === "schedule_settled") return `at the gains for ${fmt(d.payload_kg, 1)} kg: ${gainList(d.gains)}`;
  if (e.kind === "payload_estimate_used") return `${fmt(d.estimate_kg, 1)} kg (confidence ${fmt(d.confidence, 2)})`;
  return by.trim();
}

export function runMarks(events) {
  return events.filter((e) => e.t_s !== null && e.t_s !== undefined &&
      (MARKED_EVENTS.includes(e.kind) || (e.kind === "state" && LATCHED.includes(e.data.new))))
    .map((e) => ({ x: e.t_s, kind: e.kind === "state" ? e.data.new : e.kind, label: `${eventKind(e)} ${eventLabel(e)}` }));
}

// the gains a run ran with: as the loop reported them at the start, else as the run was asked for
export function runGainsUsed(run) {
  const started = run.events.find((e) => e.kind === "run_started" && e.data && e.data.gains);
  const moves = run.events.filter((e) => e.kind === "schedule_move").length;
  const moved = !run.schedule ? ""
    : moves ? `; then moved by its schedule ${moves} time${moves > 1 ? "s" : ""} (see the events)`
      : "; its schedule did not move them in this run";
  return started ? { gains: started.data.gains, from: `as the control loop applied them at the start${moved}` }
    : { gains: run.gains || {}, from: `as requested (no start record)${moved}` };
}

// the run's payload options as its record keeps them: a schedule (name and the version it resolved to), the estimate
export function runOptions(run) {
  const gains = run.schedule ? `gains: schedule “${run.schedule.name}” v${run.schedule.version}, following the payload`
    : "gains: fixed for the run (no schedule)";
  const payload = run.feed_payload_estimate ? `payload: the online estimate (typed ${fmt(run.payload_kg, 1)} kg)`
    : `payload: the typed ${fmt(run.payload_kg, 1)} kg (no online estimate)`;
  return `${gains} · ${payload}`;
}

// the trajectory as the run's record keeps it: its kind, and a planned one's payload and rate
export function trajectoryText(t) {
  const angles = (from, to) => `${fmt(from, 1)} → ${fmt(to, 1)}°`;
  if (t.kind === "planned") {
    return `trajectory: planned, ${angles(t.rest_angle_deg, t.hold_angle_deg)} for ${fmt(t.payload_kg, 1)} kg, ` +
      `at most ${fmt(t.max_rate_deg_s, 1)} °/s (the shortest within the limits)`;
  }
  if (t.kind === "lift-hold-return") return `trajectory: lift – hold – return, ${angles(t.rest_angle_deg, t.hold_angle_deg)}, ${t.shape}`;
  return `trajectory: ${t.kind}`;
}

export async function openRun(id) {
  const [run, tel] = await Promise.all([api(`/api/runs/${id}`), api(`/api/runs/${id}/telemetry?every=10`)]);
  $("#run-page").hidden = false;
  $("#overlay-page").hidden = true;
  $("#run-page").dataset.id = id;
  $("#run-title").textContent = `Run ${run.id} · ${run.controller} · ${run.payload_kg} kg · ${run.status}` +
    (run.status_reason ? ` (${run.status_reason})` : "") + ` · ${run.sample_count} samples` +
    (run.source_run_id ? ` · a simulated replay of run ${run.source_run_id}` : "");
  $("#run-options").textContent = runOptions(run);
  $("#run-trajectory").textContent = trajectoryText(run.trajectory || {});
  const used = runGainsUsed(run);
  const schema = pamlab.controllers[run.controller]?.gains || {};
  $("#run-gains-used").innerHTML = `<caption class="hint">${esc(run.controller)}, ${esc(used.from)}</caption>` +
    `<tr><th class="text">gain</th><th class="num">value</th><th class="text">unit</th></tr>` +
    Object.entries(used.gains).map(([k, v]) => `<tr><td class="text">${esc(k)}</td><td class="num" data-testid="used-gain-${esc(k)}">${gainText(v)}</td><td class="text">${esc(schema[k]?.unit || "")}</td></tr>`).join("");
  let phases = [];
  try { phases = (await phasesOf(run.trajectory)).map((p) => ({ name: p.name, start: p.start_s, end: p.end_s })); } catch { /* no shading */ }
  const lift = phases.find((p) => p.name === "lift");
  const marks = runMarks(run.events);
  const source = () => ({ phases, marks, empty: null });
  const c = tel.columns;
  const draw = (key, el, opts, data) => {
    if (pamlab.runPlots[key]) pamlab.runPlots[key].destroy();
    $(el).innerHTML = "";
    const plot = makePlot($(el), { key: "run", source, xLabel: "t since the run's start [s]", ...opts });
    plot.setData(data);
    pamlab.runPlots[key] = plot;
  };
  draw("angle", "#run-plot-angle", {
    title: "angle", yLabel: "θ [°]", range: span(0, 100), series: [["θd desired", "#222", [6, 4]], ["θ measured", "#2360b8"]],
    topAxis: lift ? { label: "since the lift [s]", values: sinceLift(lift.start) } : undefined,
  }, [c.t_s, c.angle_desired_deg, c.angle_deg]);
  draw("pressure", "#run-plot-pressure", {
    title: "pressure", yLabel: "p [kPa]", range: span(0, 850), series: [["pd desired", "#222", [6, 4], 0], ["p measured", "#c50", undefined, 0]],
  }, [c.t_s, c.pressure_desired_kpa, c.pressure_kpa]);
  draw("valve", "#run-plot-valve", {
    title: "valve command", yLabel: "u [V]", range: symmetric(5.2), series: [["u", "#111"], ["u feedforward", "#2a7"], ["u feedback", "#a2a"]],
  }, [c.t_s, c.u_v, c.u_feedforward_v, c.u_feedback_v]);
  const err = c.angle_deg.map((a, i) => (a === null || c.angle_desired_deg[i] === null ? null : c.angle_desired_deg[i] - a));
  draw("error", "#run-plot-error", {
    title: "tracking error", yLabel: "θd − θ [°]", range: symmetric(2), series: [["θd − θ", "#c8101e"]],
  }, [c.t_s, err]);
  showTwin(run, phases);
  showReplayForm(run, c, used.gains);
  const m = run.metrics || {};
  const keys = ["nu", "omega", "rms_error_deg", "max_error_deg", "lag_s", "overshoot_deg", "undershoot_deg", "settling_time_s", "steady_state_error_deg"];
  const rows = [["whole run", m], ...Object.entries(m.phases || {}).map(([name, s]) => [name.replace("_", " "), s])];
  $("#run-metrics").innerHTML = `<tr><th class="text">phase</th>${keys.map(metricHead).join("")}</tr>` +
    rows.map(([name, s]) => `<tr><td class="text">${esc(name)}</td>${keys.map((k) => `<td class="num">${fmt(s[k], METRICS[k].digits)}</td>`).join("")}</tr>`).join("");
  $("#run-events").innerHTML = run.events.map((e) => `<li><span class="t">${fmt(e.t_s, 2)} s</span>` +
    `<span class="kind k-${esc(e.kind === "state" ? e.data.new : e.kind)}">${esc(eventKind(e))}</span>${esc(eventLabel(e))}</li>`).join("");
}

export async function download(format) {
  const id = $("#run-page").dataset.id;
  const res = await fetch(`/api/runs/${id}/telemetry?format=${format}`, { headers: { Authorization: `Bearer ${pamlab.token}` } });
  if (!res.ok) { note(`export failed: HTTP ${res.status}`, "error"); return; }
  const url = URL.createObjectURL(await res.blob());
  const a = Object.assign(document.createElement("a"), { href: url, download: `run-${id}.${format}` });
  a.click();
  URL.revokeObjectURL(url);
}
$("#export-json").addEventListener("click", () => download("json"));
$("#export-csv").addEventListener("click", () => download("csv"));
$("#export-mcap").addEventListener("click", () => download("mcap"));

export let overlayPlot = null;
$("#overlay").addEventListener("click", async () => {
  const ids = $$(".pick:checked").map((el) => el.dataset.id);
  if (ids.length < 2) { note("pick two or more runs to overlay", "error"); return; }
  const cmp = await api(`/api/runs/compare?ids=${ids.join(",")}`);
  $("#overlay-page").hidden = false;
  $("#run-page").hidden = true;
  // one common time axis: every run resampled onto the first run's grid
  const base = cmp.runs[0].t_s;
  const interp = (t, xs, ys) => {
    let j = 0;
    return t.map((x) => {
      while (j < xs.length - 1 && xs[j + 1] < x) j += 1;
      return x < xs[0] || x > xs[xs.length - 1] ? null : ys[j];
    });
  };
  const colours = ["#2360b8", "#c50", "#2a7", "#a2a", "#c8101e", "#777"];
  const data = [base, cmp.runs[0].angle_desired_deg, ...cmp.runs.map((r) => interp(base, r.t_s, r.angle_deg))];
  const series = [["θd (first run)", "#222", [6, 4]], ...cmp.runs.map((r, i) => [`#${r.id} ${r.controller} ${r.payload_kg} kg`, colours[i % colours.length]])];
  if (overlayPlot) overlayPlot.destroy();
  $("#overlay-plot").innerHTML = "";
  overlayPlot = makePlot($("#overlay-plot"), {
    title: "angle, aligned on the start of the lift", yLabel: "θ [°]", xLabel: "t since the start of the lift [s]",
    range: span(0, 100), key: "overlay", height: 300, series, source: () => ({ phases: [], marks: [], empty: null }),
  });
  overlayPlot.setData(data);
  $("#overlay-table").innerHTML = `<tr><th class="text">run</th><th class="text">controller</th><th class="num">payload [kg]</th>` +
    `${metricHead("nu")}${metricHead("omega")}<th class="num" title="${esc(METRICS.j.title)}">J (weights ν ${cmp.weights.nu}, ω ${cmp.weights.omega})</th></tr>` +
    cmp.runs.map((r) => `<tr><td class="text">#${r.id}</td><td class="text">${esc(r.controller)}</td><td class="num">${fmt(r.payload_kg, 1)}</td>` +
      `<td class="num">${fmt(r.nu, METRICS.nu.digits)}</td><td class="num">${fmt(r.omega, METRICS.omega.digits)}</td><td class="num">${fmt(r.j, METRICS.j.digits)}</td></tr>`).join("");
});
