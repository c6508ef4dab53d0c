// Run control: the trajectory, the exact gains a run will use, start, stop, reset, lower, move.
import { api, note } from "./api.js";
import { bannerAction, moveTo } from "./banner.js";
import { makePlot, span } from "./plots.js";
import { pamlab } from "./state.js";
import { $, $$, debounce, esc, fmt, gainText } from "./util.js";

// ---------------------------------------------------------------- run control
export function trajectorySpec(form) {
  const f = new FormData(form);
  const kind = f.get("kind");
  const num = (k) => Number(f.get(k));
  const pairs = (k) => String(f.get(k)).split(",").filter((x) => x.trim()).map((x) => {
    const [t, a] = x.split(":").map(Number);
    return { time_s: t, angle_deg: a };
  });
  if (kind === "steps") return { kind, initial_angle_deg: num("initial_angle_deg"), steps: pairs("steps"), ramp_s: num("ramp_s"), duration_s: num("duration_s") };
  if (kind === "waypoints") return { kind, points: pairs("points"), shape: f.get("shape"), hold_after_s: num("hold_after_s") };
  if (kind === "planned") {
    // planned for the run's own payload (the API refuses a plan for another: docs/admission.md)
    return { kind, payload_kg: num("payload_kg"), rest_angle_deg: num("planned_rest_angle_deg"), hold_angle_deg: num("planned_hold_angle_deg"),
      hold_s: num("planned_hold_s"), max_rate_deg_s: num("planned_max_rate_deg_s") };
  }
  const spec = { kind, shape: f.get("shape") };
  for (const k of ["rest_angle_deg", "hold_angle_deg", "rest_s", "lift_s", "hold_s", "return_s", "final_rest_s"]) spec[k] = num(k);
  return spec;
}

export let previewPlot = null;
export let previewPhases = [];
// previews overlap when the form changes faster than the service answers (a loaded machine): only the
// newest request's answer is shown, or an older one's refusal could stand for the form as it is now
let previewRequest = 0;
export async function updatePreview() {
  const request = ++previewRequest;
  const form = $("#run-form");
  $$(".kind", form).forEach((el) => { el.hidden = !el.classList.contains(`kind-${form.kind.value}`); });
  $(".shape", form).hidden = ["steps", "planned"].includes(form.kind.value);
  try {
    // with the run's controller, gains and payload: the admission's prediction of the run (docs/admission.md)
    const chosen = currentRunGains();
    const body = { trajectory: trajectorySpec(form), controller: form.controller.value, payload_kg: Number(form.payload_kg.value) };
    if (!chosen.schedule) body.gains = chosen.gains;
    if (form.kind.value === "planned") body.fastest_rate = true; // and the fastest rate it would admit
    const p = await api("/api/trajectory/preview", { method: "POST", body });
    if (request !== previewRequest) return;
    showPlan(p);
    previewPhases = p.phases.map((ph) => ({ name: ph.name, start: ph.start_s, end: ph.end_s }));
    const pr = p.prediction;
    const predicted = pr ? ` · predicted ${fmt(pr.peak_speed_deg_s, 0)} °/s, RMS ${fmt(pr.rms_error_deg, 1)}°` : "";
    const title = `θd preview · ${fmt(p.duration_s, 1)} s · peak ${fmt(p.peak_rate_deg_s, 1)} °/s${predicted}`;
    if (!previewPlot) {
      previewPlot = makePlot($("#preview"), {
        title, yLabel: "θd [°]", range: span(0, 100), key: "preview", height: 190, series: [["θd", "#2360b8"]],
        source: () => ({ phases: previewPhases, marks: [], empty: null }),
      });
    }
    previewPlot.setData([p.t_s, p.angle_deg]);
    previewPlot.root.querySelector(".u-title").textContent = title;
    $("#run-error").textContent = pr && !pr.admitted ? `would be refused: ${pr.reason}` : "";
  } catch (err) {
    if (request !== previewRequest) return;
    $("#run-error").textContent = err.message;
    showPlan(null);
  }
}
$("#run-form").addEventListener("input", debounce(updatePreview, 250));

// a planned trajectory's moves as the planner made them, what binds each, and the fastest rate admitted
export function showPlan(p) {
  const note = $("#plan-note");
  const fastest = $("#plan-fastest");
  const plan = p?.plan;
  note.hidden = !plan;
  fastest.hidden = true;
  if (!plan) return;
  const pr = p.prediction;
  const move = (name, s, rate, binding) => `${name} <b>${fmt(s, 1)} s</b> at ${fmt(rate, 1)} °/s (bound by ${esc(binding)})`;
  note.innerHTML = `plan: ${move("lift", plan.lift_s, plan.lift_rate_deg_s, plan.binding_lift)}, ` +
    `${move("return", plan.return_s, plan.return_rate_deg_s, plan.binding_return)}; ` +
    `≤ ${fmt(plan.peak_accel_deg_s2, 0)} °/s², jerk ${fmt(plan.jerk_deg_s3, 0)} °/s³` +
    (pr ? ` · predicted with ${esc(pr.controller)} at ${fmt(pr.payload_kg, 1)} kg on ${esc(pr.plant)}: peak speed <b>${fmt(pr.peak_speed_deg_s, 1)} °/s</b> ` +
      `(admitted ≤ ${fmt(pr.speed_limit_deg_s, 0)}), RMS error <b>${fmt(pr.rms_error_deg, 2)}°</b>, max <b>${fmt(pr.max_error_deg, 2)}°</b>` : "");
  const rate = plan.fastest_admitted_rate_deg_s;
  const typed = Number($("#run-form").planned_max_rate_deg_s.value);
  if (pr && !pr.admitted && Number.isFinite(rate) && rate < typed) {
    fastest.hidden = false;
    fastest.dataset.rate = String(rate);
    fastest.textContent = `Plan at ${fmt(rate, 1)} °/s (the fastest admitted)`;
  }
}
$("#plan-fastest").addEventListener("click", (ev) => {
  $("#run-form").planned_max_rate_deg_s.value = ev.target.dataset.rate;
  updatePreview();
});

// ---- the gains a run will use: shown and sent, never left to the server's defaults
export function defaultsOf(controller) {
  const schema = pamlab.controllers[controller];
  return schema ? Object.fromEntries(Object.entries(schema.gains).map(([k, info]) => [k, info.default])) : {};
}

export function runGainSources(controller) {
  const out = [];
  if (pamlab.status && controller === pamlab.status.controller) {
    out.push({ key: "active", label: `active values of ${controller}`, gains: { ...pamlab.status.gains } });
  }
  const presets = pamlab.presets.filter((p) => p.controller === controller)
    .sort((a, b) => String(b.created_at).localeCompare(String(a.created_at)));
  for (const p of presets) {
    out.push({ key: `preset:${p.id}`, label: `preset “${p.name}” (${p.created_by})`, gains: { ...defaultsOf(controller), ...p.gains } });
  }
  out.push({ key: "defaults", label: `defaults of ${controller}`, gains: defaultsOf(controller) });
  // stored schedules of this controller: the run's gains then follow the payload; never the default choice
  for (const s of pamlab.schedules.filter((x) => x.controller === controller)) {
    out.push({ key: `schedule:${s.id}`, label: `schedule “${s.name}” v${s.version}`, schedule: s, gains: {} });
  }
  return out;
}

export async function loadSchedules() {
  try {
    pamlab.schedules = await api("/api/tuning/schedules");
  } catch (err) {
    if (err.status !== 401) note(`gain schedules: ${err.message}`, "error");
  }
  refreshRunGains();
}

export const hasFeedforward = (controller) => controller.startsWith("ff");

// what the payload option does in this run, in words: the feedforward's payload and a schedule's
export function payloadNote(controller, chosen, typedKg, feed) {
  const typed = `the typed ${fmt(typedKg, 1)} kg`;
  if (chosen.schedule) {
    return feed
      ? ` It starts at the gains for ${typed}; once the online payload estimate is confident, the gains follow it` +
          (hasFeedforward(controller) ? ", and so does the feedforward." : ".")
      : ` It reads ${typed} all run (no online estimate): the gains stay at the schedule's values for that payload.`;
  }
  if (!feed) return "";
  return hasFeedforward(controller)
    ? ` The feedforward uses the online payload estimate instead of ${typed} once the estimate is confident.`
    : ` ${controller} has no feedforward: the online payload estimate is only recorded in this run.`;
}

export function renderSchedule(schedule, controller) {
  const schema = pamlab.controllers[controller]?.gains || {};
  const names = Object.keys(schema).length ? Object.keys(schema) : Object.keys(schedule.gains[0] || {});
  // the gains that differ between the points (the scheduled ones) in bold
  const varies = (g) => new Set(schedule.gains.map((point) => gainText(point[g]))).size > 1;
  $("#run-schedule").innerHTML = `<caption class="hint">payload → gains, read-only; bold: the gains that change</caption>` +
    `<tr><th class="text">gain</th>${schedule.payloads_kg.map((m) => `<th class="num">${fmt(m, 1)} kg</th>`).join("")}</tr>` +
    names.map((g) => `<tr class="${varies(g) ? "varies" : ""}"><td class="text">${esc(g)} <small>${esc(schema[g]?.unit || "")}</small></td>` +
      schedule.gains.map((point, i) => `<td class="num" data-testid="run-schedule-${esc(g)}-${i}">${gainText(point[g])}</td>`).join("") +
      "</tr>").join("");
}

export const chosenSource = {}; // controller -> the source the operator picked for it
export let runGainsKey = "";
export function currentRunGains() {
  const controller = $("#run-form").controller.value;
  const sources = runGainSources(controller);
  // the active values if this is the active controller, else the newest preset of it, else its defaults
  return sources.find((s) => s.key === chosenSource[controller]) || sources[0];
}

export function refreshRunGains() {
  const controller = $("#run-form").controller.value;
  const sources = runGainSources(controller);
  const chosen = currentRunGains();
  const select = $("#run-gains-source");
  const key = JSON.stringify(sources.map((s) => [s.key, s.label]));
  if (key !== runGainsKey) {
    runGainsKey = key;
    select.innerHTML = sources.map((s) => `<option value="${esc(s.key)}">${esc(s.label)}</option>`).join("");
  }
  select.value = chosen.key;
  const form = $("#run-form");
  const payloadText = payloadNote(controller, chosen, Number(form.payload_kg.value), form.feed_payload_estimate.checked);
  const hint = $("#run-gains-hint");
  $("#run-gains").hidden = Boolean(chosen.schedule);
  $("#run-schedule-box").hidden = !chosen.schedule;
  if (chosen.schedule) {
    const s = chosen.schedule;
    renderSchedule(s, controller);
    hint.textContent = `The gains follow the payload: ${chosen.label} of ${controller}, linear between these points, ` +
      `held beyond them, each move eased in over ${gainText(s.slew_s)} s.${payloadText}`;
    hint.classList.remove("warn");
    return;
  }
  const schema = pamlab.controllers[controller]?.gains || {};
  const names = Object.keys(schema);
  $("#run-gains").innerHTML = `<tr><th class="text">gain</th><th class="num">value</th><th class="text">unit</th></tr>` +
    names.map((g) => `<tr><td class="text">${esc(g)}</td><td class="num" data-testid="run-gain-${esc(g)}">${gainText(chosen.gains[g])}</td><td class="text">${esc(schema[g].unit)}</td></tr>`).join("");
  const pendingHere = chosen.key === "active" && Object.keys(pamlab.pending).length;
  hint.textContent = `The run uses exactly these gains: the ${chosen.label}.${payloadText}` +
    (pendingHere ? " Changes pending in Gains are not applied and not in this run: apply or discard them first." : "");
  hint.classList.toggle("warn", Boolean(pendingHere));
}

$("#run-gains-source").addEventListener("change", (ev) => {
  chosenSource[$("#run-form").controller.value] = ev.target.value;
  refreshRunGains();
});
$("#run-form").controller.addEventListener("change", refreshRunGains);
$("#run-form").feed_payload_estimate.addEventListener("change", refreshRunGains);
$("#run-form").payload_kg.addEventListener("input", refreshRunGains);

$("#run-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const form = ev.target;
  const controller = form.controller.value;
  const chosen = currentRunGains();
  const feed = form.feed_payload_estimate.checked;
  const body = {
    trajectory: trajectorySpec(form), payload_kg: Number(form.payload_kg.value), controller, gains: chosen.gains,
    feed_payload_estimate: feed,
  };
  // a schedule sets every gain at the start and as the payload moves: no typed gains go with it
  if (chosen.schedule) body.schedule = { name: chosen.schedule.name, version: chosen.schedule.version };
  if (pamlab.sessionId) body.presence_session = pamlab.sessionId; // the arm holds if this panel's link is gone
  if (form.position_first.checked) body.position_rate_deg_s = 5; // outside the start band: a ramp there first
  try {
    const run = await api("/api/runs", { method: "POST", body });
    pamlab.pendingRun = run.id;
    pamlab.runPayload = body.payload_kg;
    $("#run-error").textContent = "";
    const using = chosen.schedule ? chosen.label : `the ${chosen.label}`;
    note(`run ${run.id} started: ${controller} with ${using}${feed ? ", on the online payload estimate" : ""}`, "ok");
  } catch (err) {
    $("#run-error").textContent = err.message;
  }
});

export async function command(path, body, done) {
  try {
    await api(path, { method: "POST", body });
    if (done) note(done, "ok");
    return true;
  } catch (err) {
    note(err.message, "error");
    return false;
  }
}
$("#run-stop").addEventListener("click", () => {
  const positioning = pamlab.stateName === "POSITIONING" ? pamlab.pendingRun : null;
  const run = pamlab.status?.current_run ?? (pamlab.run && pamlab.run.endT === null ? pamlab.run.id : positioning);
  if (run) command(`/api/runs/${run}/stop`, undefined, `run ${run} stopped: HOLD`);
  else note("no run in progress", "error");
});
$("#reset").addEventListener("click", () => bannerAction("reset"));
$("#lower").addEventListener("click", () => bannerAction("lower"));
$("#move-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  moveTo(Number(new FormData(ev.target).get("angle_deg")));
});
$("#sim-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target);
  command("/api/sim/payload", { payload_kg: Number(f.get("payload_kg")), ramp_s: Number(f.get("ramp_s")) },
    `simulated payload to ${f.get("payload_kg")} kg over ${f.get("ramp_s")} s`);
});
