// The live plots and readouts: a 30-s window of the telemetry, drawn from animation frames.
import { api } from "./api.js";
import { makePlot, span, symmetric } from "./plots.js";
import { WINDOW_S, pamlab } from "./state.js";
import { showRunClock } from "./telemetry.js";
import { $, fmt } from "./util.js";

// ticks to the control clock of the samples (t), from the latest sample
export let lastSample = null;
export function controlTime(tick) {
  if (!lastSample || tick === null || tick === undefined) return lastSample ? lastSample.t : 0;
  return lastSample.t + (tick - lastSample.tick) * pamlab.dt;
}

// the live plots' time: since the run's start while a run is on the plots, else seconds before now
export const live = { t: [], angle: [], angleD: [], p: [], pD: [], u: [], uff: [], ufb: [], err: [] };

export function liveOrigin() {
  const run = pamlab.run;
  const latest = live.t.length ? live.t[live.t.length - 1] : 0;
  if (run && (run.endT === null || run.endT > latest - WINDOW_S)) return { t0: run.startT, run };
  return { t0: latest, run: null };
}

export function liveSource(emptyWhenNoReference) {
  return () => {
    const { t0, run } = liveOrigin();
    const phases = run ? run.phases.map((p) => ({ name: p.name, start: p.start_s, end: p.end_s })) : [];
    const marks = pamlab.marks.map((m) => ({ x: m.t - t0, kind: m.kind, label: m.label }));
    let empty = null;
    if (emptyWhenNoReference && !live.err.some((v) => v !== null)) empty = "no reference outside a run: nothing to track";
    return { phases, marks, empty };
  };
}

export const sinceLift = (liftS) => (_u, ticks) => ticks.map((v) => (liftS === null || liftS === undefined ? "" : (v - liftS).toFixed(0)));

export function makeLivePlots() {
  const common = (extra) => ({ key: "live", source: liveSource(false), ...extra });
  pamlab.plots.angle = makePlot($("#plot-angle"), common({
    title: "angle", yLabel: "θ [°]", range: span(0, 100),
    series: [["θd desired", "#222", [6, 4]], ["θ measured", "#2360b8"]],
    topAxis: { label: "since the lift [s]", values: (u, ticks) => sinceLift(liveOrigin().run?.liftS ?? null)(u, ticks) },
  }));
  pamlab.plots.pressure = makePlot($("#plot-pressure"), common({
    title: "pressure", yLabel: "p [kPa]", range: span(0, 850), series: [["pd desired", "#222", [6, 4], 0], ["p measured", "#c50", undefined, 0]],
  }));
  pamlab.plots.valve = makePlot($("#plot-valve"), common({
    title: "valve command", yLabel: "u [V]", range: symmetric(5.2),
    series: [["u", "#111"], ["u feedforward", "#2a7"], ["u feedback", "#a2a"]],
  }));
  pamlab.plots.error = makePlot($("#plot-error"), {
    key: "live", source: liveSource(true), title: "tracking error", yLabel: "θd − θ [°]", range: symmetric(2),
    series: [["θd − θ", "#c8101e"]],
  });
}

export function addSample(s) {
  pamlab.samplesSeen += 1;
  if (lastSample && s.tick > lastSample.tick) pamlab.dt = (s.t - lastSample.t) / (s.tick - lastSample.tick);
  lastSample = s;
  trackRun(s);
  live.t.push(s.t); live.angle.push(s.angle_deg); live.angleD.push(s.angle_desired_deg);
  live.p.push(s.pressure_kpa); live.pD.push(s.pressure_desired_kpa);
  live.u.push(s.u_v); live.uff.push(s.u_feedforward_v); live.ufb.push(s.u_feedback_v); live.err.push(s.error_deg);
  let drop = 0;
  while (drop < live.t.length && live.t[drop] < s.t - WINDOW_S) drop += 1;
  if (drop) for (const k in live) live[k].splice(0, drop);
  while (pamlab.marks.length && pamlab.marks[0].t < s.t - WINDOW_S) pamlab.marks.shift();
}

export function trackRun(s) {
  const run = pamlab.run;
  if (s.run_id > 0 && (!run || run.id !== s.run_id)) {
    pamlab.run = { id: s.run_id, startT: s.t, endT: null, phases: [], liftS: null };
    loadRunPhases(pamlab.run);
  } else if (run && run.endT === null && s.run_id !== run.id) {
    run.endT = s.t;
  }
}

export async function phasesOf(trajectory) {
  const p = await api("/api/trajectory/preview", { method: "POST", body: { trajectory, rate_hz: 1 } });
  return p.phases;
}

export async function loadRunPhases(run) {
  try {
    const record = await api(`/api/runs/${run.id}`);
    run.phases = await phasesOf(record.trajectory);
    const lift = run.phases.find((p) => p.name === "lift");
    run.liftS = lift ? lift.start_s : null;
  } catch { /* the plots go on without phases */ }
}

export let lastDraw = 0;
// Readouts and plots are redrawn from animation frames, never per message: in a browser without a GPU each
// change of the page costs a layout and a raster, and at the telemetry's 50 Hz the readouts alone took
// about 40 % of a core (headless Chromium, measured), beside the control loop on the same two cores.
export const READOUT_MS = 100;
export const PLOT_MS = 66;
export let lastReadout = 0;
export let readoutSample = null;
export let drawnSamples = 0;
export function showReadouts() {
  const last = lastSample;
  if (!last || last === readoutSample) return;
  readoutSample = last;
  $("#angle").textContent = fmt(last.angle_deg, 1);
  $("#pressure").textContent = fmt(last.pressure_kpa, 0);
  $("#payload").textContent = fmt(last.payload_kg, 1);
  $("#payload-estimate").textContent =
    last.payload_estimate_kg === null ? "—" : `${fmt(last.payload_estimate_kg, 1)} ± ${fmt(last.payload_estimate_sigma_kg, 1)}`;
  showRunClock(last);
}

export function redraw(now) {
  if (pamlab.connected && now - lastReadout >= READOUT_MS) {
    lastReadout = now;
    showReadouts();
  }
  // about 15 frames a second, and only when samples came: enough to read, and it leaves the cores to the loop
  const fresh = pamlab.samplesSeen !== drawnSamples;
  if (fresh && now - lastDraw >= PLOT_MS && !pamlab.paused && pamlab.plots.angle && live.t.length) {
    lastDraw = now;
    drawnSamples = pamlab.samplesSeen;
    const { t0, run } = liveOrigin();
    const xs = live.t.map((t) => t - t0);
    const plots = pamlab.plots;
    plots.angle.setData([xs, live.angleD, live.angle]);
    plots.pressure.setData([xs, live.pD, live.p]);
    plots.valve.setData([xs, live.u, live.uff, live.ufb]);
    plots.error.setData([xs, live.err]);
    const label = run ? `t since the start of run ${run.id} [s]` : "t before now [s]";
    const liftLabel = run && run.liftS !== null ? "since the lift [s]" : "";
    for (const p of Object.values(plots)) {
      // the cursor away from the plots: the legends show the latest values
      if (!(p.cursor.left >= 0)) p.setLegend({ idx: xs.length - 1 });
      const top = p.axes[2];
      if (p.axes[0].label !== label || (top && top.label !== liftLabel)) {
        p.axes[0].label = label;
        if (top) top.label = liftLabel;
        p.redraw(false, true);
      }
    }
    $("#live-axis").textContent = run ? `run ${run.id}, time since its start (shaded: its phases)` : "last 30 s";
  }
  requestAnimationFrame(redraw);
}

$("#pause").addEventListener("click", () => {
  pamlab.paused = !pamlab.paused;
  $("#pause").textContent = pamlab.paused ? "Resume" : "Pause";
});
