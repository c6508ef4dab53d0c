// The run page's counterfactual replay (POST /api/runs/{id}/replay, app/services/replay.py): the recorded run's
// trajectory and payload changes on a plant (a preset or a stored model at a version), under a controller and
// gains of the operator's choice; the replay, a simulated run of its own, drawn over the recorded one with both
// runs' metrics. Viewers see the form greyed out (the API refuses them).
import { VIEWER_TITLE, canOperate } from "./auth.js";
import { api } from "./api.js";
import { makePlot, span } from "./plots.js";
import { pamlab } from "./state.js";
import { $, METRICS, esc, fmt, gainText, metricHead } from "./util.js";

// pamcore.plant.PLANT_PRESETS: the API takes these names as models; it lists only the stored ones (GET /api/models)
export const PLANT_PRESETS = ["paper-sim", "rig-like", "hysteretic"];
const METRIC_KEYS = ["rms_error_deg", "max_error_deg", "nu", "omega", "overshoot_deg", "settling_time_s"];

const replay = { run: null, columns: null, gains: {}, models: [] };

// gains: the ones the run ran with (history.js runGainsUsed), the form's start for the same controller
export async function showReplayForm(run, columns, gains) {
  replay.run = run;
  replay.columns = columns;
  replay.gains = gains || {};
  $("#replay-result").hidden = true;
  $("#replay-error").textContent = "";
  const form = $("#replay-form");
  form.controller.innerHTML = Object.keys(pamlab.controllers).map((c) => `<option>${esc(c)}</option>`).join("");
  form.controller.value = run.controller in pamlab.controllers ? run.controller : form.controller.options[0]?.value;
  renderGains(run.controller === form.controller.value ? replay.gains : {});
  try {
    replay.models = (await api("/api/models")).models;
  } catch { replay.models = []; }
  form.model.innerHTML = `<optgroup label="presets">${PLANT_PRESETS.map((p) => `<option value="preset:${p}">${p}</option>`).join("")}</optgroup>` +
    (replay.models.length ? `<optgroup label="stored models">${replay.models.map((m) => `<option value="model:${esc(m.name)}">${esc(m.name)}</option>`).join("")}</optgroup>` : "");
  await renderVersions();
  const operate = canOperate();
  for (const el of form.elements) {
    el.disabled = !operate;
    el.title = operate ? "" : VIEWER_TITLE;
  }
}

// the gains a replay runs with, one field each, from the recorded run's (same controller) or the defaults
function renderGains(from) {
  const controller = $("#replay-form").controller.value;
  const schema = pamlab.controllers[controller]?.gains || {};
  $("#replay-gains").innerHTML = Object.entries(schema).map(([g, info]) => {
    const v = g in (from || {}) ? from[g] : info.default;
    return `<label>${esc(g)} <small>${esc(info.unit)}</small><input name="gain-${esc(g)}" data-gain="${esc(g)}" type="number" step="any" ` +
      `min="${info.min}" max="${info.max}" value="${v === null || v === undefined ? "" : gainText(v)}" ` +
      `placeholder="off" data-testid="replay-gain-${esc(g)}"></label>`;
  }).join("");
}

async function renderVersions() {
  const form = $("#replay-form");
  const [kind, name] = form.model.value.split(/:(.*)/s);
  const select = form.version;
  if (kind !== "model") {
    select.innerHTML = `<option value="">—</option>`;
    select.hidden = true;
    return;
  }
  select.hidden = false;
  let versions = [];
  try { versions = await api(`/api/models/${encodeURIComponent(name)}/versions`); } catch { /* the newest only */ }
  select.innerHTML = `<option value="">newest fitted</option>` + versions.map((v) =>
    `<option value="${v.version}" ${v.status === "done" ? "" : "disabled"}>v${v.version} (${esc(v.status)}` +
    `${v.fit?.holdout_angle_rms_deg !== undefined && v.fit?.holdout_angle_rms_deg !== null ? `, held-out ${fmt(v.fit.holdout_angle_rms_deg, 2)}°` : ""})</option>`).join("");
}

export function replayBody(form) {
  const gains = {};
  for (const input of form.querySelectorAll("[data-gain]")) {
    gains[input.dataset.gain] = input.value.trim() === "" ? null : Number(input.value);
  }
  const [, name] = form.model.value.split(/:(.*)/s);
  const model = { name };
  if (form.version.value) model.version = Number(form.version.value);
  return { controller: form.controller.value, gains, model };
}

// one x axis for the plot: the replay's samples at the recorded run's times (both from their run's start)
const onGrid = (base, xs, ys) => {
  let j = 0;
  return base.map((x) => {
    while (j < xs.length - 1 && xs[j + 1] <= x) j += 1;
    return xs.length && x >= xs[0] && x <= xs[xs.length - 1] ? ys[j] : null;
  });
};

// the plant a replay ran on, as its record keeps it (the replay event): a preset, or a stored model's version
export function modelText(made) {
  const m = (made.events || []).find((e) => e.kind === "replay")?.data?.model;
  if (!m) return "the model";
  if (m.version === null || m.version === undefined) return `preset ${m.name}`;
  return `model ${m.name} v${m.version} (${m.base})`;
}

async function showReplay(source, made) {
  const tel = await api(`/api/runs/${made.id}/telemetry?every=10`);
  const c = replay.columns;
  const r = tel.columns;
  $("#replay-result").hidden = false;
  $("#replay-note").textContent = `replay run ${made.id}: ${made.controller} on ${modelText(made)}, ${made.sample_count} samples` +
    " (it is also in the run list)";
  if (pamlab.runPlots.replay) pamlab.runPlots.replay.destroy();
  $("#run-plot-replay").innerHTML = "";
  const plot = makePlot($("#run-plot-replay"), {
    title: "angle: recorded and the replay", yLabel: "θ [°]", range: span(0, 100), key: "run",
    xLabel: "t since the run's start [s]", source: () => ({ phases: [], marks: [], empty: null }),
    series: [["θd", "#222", [6, 4]], [`θ run ${source.id}`, "#2360b8"], [`θ replay ${made.id}`, "#c50"]],
  });
  plot.setData([c.t_s, c.angle_desired_deg, c.angle_deg, onGrid(c.t_s, r.t_s, r.angle_deg)]);
  pamlab.runPlots.replay = plot;
  const row = (label, run) => `<tr data-testid="replay-metrics-${run.id}"><td class="text">${esc(label)}</td>` +
    METRIC_KEYS.map((k) => `<td class="num">${fmt(run.metrics?.[k], METRICS[k].digits)}</td>`).join("") + "</tr>";
  $("#replay-metrics").innerHTML = `<tr><th class="text">run</th>${METRIC_KEYS.map(metricHead).join("")}</tr>` +
    row(`#${source.id} recorded (${source.controller})`, source) + row(`#${made.id} replay (${made.controller})`, made);
}

$("#replay-form").controller.addEventListener("change", () => {
  const form = $("#replay-form");
  renderGains(replay.run && replay.run.controller === form.controller.value ? replay.gains : {});
});
$("#replay-form").model.addEventListener("change", renderVersions);
$("#replay-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const source = replay.run;
  if (!source) return;
  const button = $("#replay-start");
  $("#replay-error").textContent = "";
  button.disabled = true;
  button.textContent = "Replaying …";
  try {
    const made = await api(`/api/runs/${source.id}/replay`, { method: "POST", body: replayBody(ev.target) });
    await showReplay(source, made);
  } catch (err) {
    $("#replay-error").textContent = err.message;
  } finally {
    button.disabled = !canOperate();
    button.textContent = "Replay";
  }
});
