// The live telemetry kept for the plots: a 30-s window of samples, the run on it, and its refill from the
// run's record after a reload. Drawn by liveplots.js.
import { api } from "./api.js";
import { eventLabel } from "./history.js";
import { addLiveEvent } from "./telemetry.js";
import { LATCHED, MARKED_EVENTS, WINDOW_S, pamlab } from "./state.js";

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
    // the first sample this page sees is of a run under way (a reload, a panel opened mid-run): the plots
    // and the events refill from what the run recorded, instead of starting empty
    const joined = live.t.length <= 1;
    loadRunPhases(pamlab.run, joined ? s : null);
  } else if (run && run.endT === null && s.run_id !== run.id) {
    run.endT = s.t;
  }
}

export async function phasesOf(trajectory) {
  const p = await api("/api/trajectory/preview", { method: "POST", body: { trajectory, rate_hz: 1 } });
  return p.phases;
}

export async function loadRunPhases(run, joinedAt = null) {
  try {
    const record = await api(`/api/runs/${run.id}`);
    if (joinedAt) await refill(run, record, joinedAt);
    run.phases = await phasesOf(record.trajectory);
    const lift = run.phases.find((p) => p.name === "lift");
    run.liftS = lift ? lift.start_s : null;
  } catch { /* the plots go on without phases */ }
}

const REFILL_EVERY = 20; // 1-kHz samples to one kept: the live telemetry's 50 Hz

// The run's recorded samples before the first live one, on the live clock (by tick), and its events.
async function refill(run, record, first) {
  const tel = await api(`/api/runs/${run.id}/telemetry?every=${REFILL_EVERY}`);
  const c = tel.columns;
  if (!c.tick || !c.tick.length) return;
  const dt = pamlab.dt;
  const at = (tick) => first.t + (tick - first.tick) * dt;
  run.startT = at(c.tick[0]) - c.t_s[0]; // the exact start, from the record's own clock
  const latest = live.t.length ? live.t[live.t.length - 1] : first.t;
  const keep = [];
  for (let i = 0; i < c.tick.length; i++) {
    const t = at(c.tick[i]);
    if (c.tick[i] < first.tick && t >= latest - WINDOW_S) keep.push(i);
  }
  const col = (name) => keep.map((i) => c[name]?.[i] ?? null);
  const angle = col("angle_deg"), angleD = col("angle_desired_deg");
  const before = {
    t: keep.map((i) => at(c.tick[i])), angle, angleD, p: col("pressure_kpa"), pD: col("pressure_desired_kpa"),
    u: col("u_v"), uff: col("u_feedforward_v"), ufb: col("u_feedback_v"),
    err: angle.map((a, k) => (a === null || angleD[k] === null ? null : angleD[k] - a)),
  };
  for (const k in live) live[k].unshift(...before[k]);
  pamlab.refilled = keep.length;
  // the run's events before the first live one, on the same clocks (their ticks), oldest first
  const events = (record.events || []).filter((e) => Number.isFinite(e.tick) && e.tick < first.tick);
  for (const e of events) addLiveEvent({ ...e, wall: first.wall + (e.tick - first.tick) * dt });
  const marks = events.filter((e) => MARKED_EVENTS.includes(e.kind) || (e.kind === "state" && LATCHED.includes(e.data?.new)))
    .map((e) => ({ t: at(e.tick), kind: e.kind, label: eventLabel(e) }));
  pamlab.marks.unshift(...marks.filter((m) => m.t >= latest - WINDOW_S));
}

