// The run page's twin overlay (GET /api/runs/{id}/twin, app/services/replay.py): the recorded angle and
// pressure beside the model's replay of the run's own commands, with the RMS differences per phase.
import { api } from "./api.js";
import { makePlot, span } from "./plots.js";
import { pamlab } from "./state.js";
import { $, fmt } from "./util.js";

export async function showTwin(run, phases) {
  const box = $("#run-twin");
  const note = $("#run-twin-note");
  if (pamlab.runPlots.twin) { pamlab.runPlots.twin.destroy(); delete pamlab.runPlots.twin; }
  $("#run-plot-twin").innerHTML = "";
  box.hidden = false;
  if (["pending", "running"].includes(run.status)) { note.textContent = "the twin is of a run that has ended"; return; }
  let twin;
  try {
    twin = await api(`/api/runs/${run.id}/twin?every=10`);
  } catch (err) {
    note.textContent = `no twin: ${err.message}`;
    return;
  }
  const m = twin.model;
  const version = m.version === null || m.version === undefined ? "" : ` v${m.version}`;
  const reached = twin.phases.filter((p) => p.angle_rms_deg !== null && p.angle_rms_deg !== undefined);
  note.textContent = `model ${m.name}${version} (${m.base}), ${twin.loop} loop: RMS ${fmt(twin.angle_rms_deg, 2)}° and ` +
    `${fmt(twin.pressure_rms_kpa, 1)} kPa from the record` +
    (reached.length ? " · " + reached.map((p) => `${p.name.replace("_", " ")} ${fmt(p.angle_rms_deg, 2)}°`).join(", ") : "");
  const plot = makePlot($("#run-plot-twin"), {
    title: "angle: recorded and the model's replay", yLabel: "θ [°]", range: span(0, 100), key: "run",
    xLabel: "t since the run's start [s]", source: () => ({ phases, marks: [], empty: null }),
    series: [["θ recorded", "#2360b8"], ["θ twin", "#c50", [6, 3]]],
  });
  plot.setData([twin.t_s, twin.angle_deg, twin.twin_angle_deg]);
  pamlab.runPlots.twin = plot;
}
