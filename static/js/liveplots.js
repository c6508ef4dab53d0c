// The live view drawn: four traces in a 2x2 grid on one time axis with one cursor readout, the readouts in
// the top bar, and the age of the newest sample on the live badge. Drawn from animation frames, never per
// message; frames are dropped rather than let the panel fall behind the arm.
import { live, liveOrigin, liveSource, lastSample } from "./live.js";
import { makePlot, span, symmetric } from "./plots.js";
import { pamlab } from "./state.js";
import { showRunClock } from "./telemetry.js";
import { $, fmt } from "./util.js";

// Readouts and plots are redrawn from animation frames, never per message: in a browser without a GPU each
// change of the page costs a layout and a raster, and at the telemetry's 50 Hz the readouts alone took
// about 40 % of a core (headless Chromium, measured), beside the control loop on the same two cores.
const READOUT_MS = 100;
const PLOT_MS = 66;
// the badge: amber when the newest sample is older than this, red past STALE_S; while it is late the plots
// are not redrawn (the readouts are), so the page catches up with its messages instead of drawing old ones
export const LATE_S = 0.5;
export const STALE_S = 2;

export function makeLivePlots() {
  const common = (extra) => ({ key: "live", compact: true, onCursor: showCursor, ...extra });
  pamlab.plots.angle = makePlot($("#plot-angle"), common({
    title: "angle θ [°]", yLabel: "θ [°]", range: span(0, 100), source: liveSource(false),
    series: [["θd desired", "#222", [6, 4]], ["θ measured", "#2360b8"]],
  }));
  pamlab.plots.pressure = makePlot($("#plot-pressure"), common({
    title: "pressure p [kPa]", yLabel: "p [kPa]", range: span(0, 850), source: liveSource(false),
    series: [["pd desired", "#222", [6, 4], 0], ["p measured", "#c50", undefined, 0]],
  }));
  pamlab.plots.valve = makePlot($("#plot-valve"), common({
    title: "valve command u [V]", yLabel: "u [V]", range: symmetric(5.2), source: liveSource(false),
    series: [["u", "#111"], ["u feedforward", "#2a7"], ["u feedback", "#a2a"]],
  }));
  pamlab.plots.error = makePlot($("#plot-error"), common({
    title: "tracking error θd − θ [°]", yLabel: "θd − θ [°]", range: symmetric(2), source: liveSource(true),
    series: [["θd − θ", "#c8101e"]],
  }));
}

// One readout for the four traces: the values at the cursor, or the latest with the cursor away.
const v = (x, d) => (x === null || x === undefined ? "—" : Number(x).toFixed(d));
function showCursor(u) {
  const plots = pamlab.plots;
  if (!plots.error) return;
  const n = plots.angle.data[0].length;
  const idx = u && u.cursor.idx !== null && u.cursor.idx !== undefined && u.cursor.left >= 0 ? u.cursor.idx : n - 1;
  const el = $("#live-readout");
  if (idx < 0 || idx >= n) { el.textContent = ""; return; }
  const [t, angleD, angle] = plots.angle.data.map((s) => s[idx]);
  const [, pD, p] = plots.pressure.data.map((s) => s[idx]);
  const [, uu, uff, ufb] = plots.valve.data.map((s) => s[idx]);
  const err = plots.error.data[1][idx];
  el.innerHTML = `t <b>${v(t, 2)} s</b> · θd <b>${v(angleD, 1)}</b> θ <b>${v(angle, 1)}</b> ° · pd <b>${v(pD, 0)}</b> ` +
    `p <b>${v(p, 0)}</b> kPa · u <b>${v(uu, 2)}</b> (ff ${v(uff, 2)}, fb ${v(ufb, 2)}) V · θd − θ <b>${v(err, 2)}</b> °`;
}

let readoutSample = null;
function showReadouts() {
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

// The age of the newest sample, from its wall time (the service's clock: the panel's machine should agree
// with it, as the rig PC's own browser does). nowS is explicit so that a test can ask for any age.
export function dataAge(nowS = Date.now() / 1000) {
  return lastSample && Number.isFinite(lastSample.wall) ? nowS - lastSample.wall : null;
}

export function showAge(nowS = Date.now() / 1000) {
  if (!pamlab.connected) return;
  const age = dataAge(nowS);
  const el = $("#link");
  const grade = age === null || age <= LATE_S ? "up" : age <= STALE_S ? "late" : "stale";
  el.className = `link link-${grade}`;
  el.dataset.age = age === null ? "" : age.toFixed(3);
  const name = pamlab.reconnects ? "live (reconnected)" : "live";
  el.textContent = age === null ? name : `${name} · ${age < 10 ? age.toFixed(2) : age.toFixed(0)} s`;
}

let lastReadout = 0;
let lastDraw = 0;
let drawCost = 0;
let drawnSamples = 0;
export function redraw(now) {
  if (pamlab.connected && now - lastReadout >= READOUT_MS) {
    lastReadout = now;
    showReadouts();
    showAge();
  }
  // about 15 frames a second, and only when samples came: enough to read, and it leaves the cores to the
  // loop; a slow draw spaces the next one out, and none is drawn while the data is late
  const fresh = pamlab.samplesSeen !== drawnSamples;
  const late = (dataAge() ?? 0) > LATE_S;
  if (late && fresh) pamlab.framesDropped += 1;
  if (fresh && !late && now - lastDraw >= Math.max(PLOT_MS, 3 * drawCost) && !pamlab.paused && pamlab.plots.angle && live.t.length) {
    lastDraw = now;
    drawnSamples = pamlab.samplesSeen;
    drawLive();
    drawCost = performance.now() - now;
  }
  requestAnimationFrame(redraw);
}

function drawLive() {
  const { t0, run } = liveOrigin();
  const xs = live.t.map((t) => t - t0);
  const plots = pamlab.plots;
  plots.angle.setData([xs, live.angleD, live.angle]);
  plots.pressure.setData([xs, live.pD, live.p]);
  plots.valve.setData([xs, live.u, live.uff, live.ufb]);
  plots.error.setData([xs, live.err]);
  if (!(plots.angle.cursor.left >= 0)) showCursor(null);
  const lift = run && run.liftS !== null ? ` · lift at ${fmt(run.liftS, 1)} s` : "";
  $("#live-axis").textContent = run ? `t since the start of run ${run.id} [s] (shaded: its phases${lift})`
    : "t before now [s], last 30 s";
}

$("#pause").addEventListener("click", () => {
  pamlab.paused = !pamlab.paused;
  $("#pause").textContent = pamlab.paused ? "Resume" : "Pause";
});
