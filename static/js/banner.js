// The state's banner: what happened, what next.
import { api } from "./api.js";
import { VIEWER_TITLE, canOperate } from "./auth.js";
import { lastSample } from "./live.js";
import { command, trajectorySpec } from "./runform.js";
import { LATCHED, PAYLOAD_WARN_KG, START_BAND_DEG, STATES_FOR, pamlab } from "./state.js";
import { showState } from "./telemetry.js";
import { $, clock, fmt } from "./util.js";

// ---------------------------------------------------------------- the state's banner: what happened, what next
export let bannerKey = "";
export function showBanner() {
  const state = pamlab.stateName;
  const info = pamlab.stateInfo && pamlab.stateInfo.state === state ? pamlab.stateInfo : null;
  const down = pamlab.status && pamlab.status.control_alive === false;
  let spec = null;
  if (LATCHED.includes(state)) {
    const titles = { HOLD: "HOLD — the arm is held where it is", ESTOP: "E-STOP — valve at closed centre", FAULT: "FAULT — the loop latched a fault" };
    const cause = info?.reason || pamlab.status?.reason || "cause not reported";
    const when = info?.wall ? `at ${clock(info.wall)}${info.actor ? ` by ${info.actor}` : ""}` : "before this panel connected";
    let actions = [["reset", "Reset"], ["arrow"], ["lower", "Lower to rest"]];
    let next = state === "HOLD" ? "next: Reset, or Lower from here" : "next: Reset, then Lower";
    if (down) { actions = []; next = "the control process is restarting: wait for it, then Reset"; }
    spec = { cls: state, title: titles[state], cause, when: `${when} · ${next}`, actions };
  } else if (state === "IDLE" && pamlab.afterReset && aboveRest()) {
    spec = { cls: "info", title: "Reset done", cause: "next: lower the arm to its rest angle before the next run", when: "",
             actions: [["lower", "Lower to rest"], ["dismiss", "Dismiss"]] };
  } else if (state === "IDLE" && awayFromStart() && !pamlab.awayDismissed) {
    const start = formStartDeg();
    spec = { cls: "info", title: "The arm is away from the run's start",
             cause: `it is at ${fmt(lastAngle(), 1)}°, the trajectory starts at ${fmt(start, 1)}°`,
             when: "next: Move it there, or tick “start from where the arm is”",
             actions: [["move", `Move to ${fmt(start, 1)}°`], ["dismiss", "Dismiss"]] };
  } else if (state === "POSITIONING") {
    spec = { cls: "info", title: "POSITIONING — the arm moves at a limited rate",
             cause: pamlab.status?.reason || "", when: "STOP holds it where it is", actions: [] };
  }
  const key = JSON.stringify(spec);
  if (key === bannerKey) return;
  bannerKey = key;
  const banner = $("#banner");
  banner.hidden = !spec;
  if (!spec) return;
  banner.className = `banner banner-${spec.cls}`;
  $("#banner-title").textContent = spec.title;
  $("#banner-cause").textContent = spec.cause;
  $("#banner-when").textContent = spec.when;
  const box = $("#banner-actions");
  box.innerHTML = "";
  for (const [action, label] of spec.actions) {
    if (action === "arrow") { box.insertAdjacentHTML("beforeend", `<span class="arrow">→</span>`); continue; }
    const b = document.createElement("button");
    b.textContent = label;
    b.setAttribute("data-testid", `banner-${action}`);
    // lowering is refused from ESTOP and FAULT until a reset: the button waits for it
    const allowed = action !== "lower" || STATES_FOR.lower.includes(state);
    b.disabled = (action !== "dismiss" && !canOperate()) || !allowed;
    b.title = !canOperate() ? VIEWER_TITLE : allowed ? "" : "after the reset";
    b.addEventListener("click", () => bannerAction(action));
    box.appendChild(b);
  }
}

// the service lowers to its rest angle; the run form's rest angle is the panel's best idea of it
export function aboveRest() {
  const rest = Number($("#run-form").rest_angle_deg.value) || 10;
  return !lastSample || lastSample.angle_deg === null || lastSample.angle_deg > rest + 2;
}

// the angle the run form's trajectory starts at
export function formStartDeg() {
  const spec = trajectorySpec($("#run-form"));
  if (spec.kind === "steps") return spec.initial_angle_deg;
  if (spec.kind === "waypoints") return spec.points.length ? spec.points[0].angle_deg : NaN;
  return spec.rest_angle_deg;
}

export function lastAngle() {
  const a = lastSample?.angle_deg ?? pamlab.status?.angle_deg;
  return a === undefined ? null : a;
}

export function awayFromStart() {
  const angle = lastAngle();
  const start = formStartDeg();
  return angle !== null && Number.isFinite(start) && Math.abs(angle - start) > START_BAND_DEG;
}

export async function moveTo(angle) {
  return command("/api/move", { angle_deg: angle, rate_deg_s: 5 }, `moving to ${fmt(angle, 1)}° at 5 °/s`);
}

// the payload the rig says is on the arm (simulated, emulated, a load cell) beside the one typed for the run
export function showRigPayload() {
  const el = $("#rig-payload");
  const d = pamlab.status?.driver;
  if (!d || !d.name) { el.hidden = true; return; }
  const typed = pamlab.status?.current_run && pamlab.runPayload !== undefined ? pamlab.runPayload
    : Number($("#run-form").payload_kg.value);
  const rig = d.payload_kg;
  el.hidden = false;
  if (rig === null || rig === undefined) {
    el.classList.remove("warn");
    el.textContent = "the rig cannot weigh the payload: compare the online estimate (est) with the typed one";
    return;
  }
  const source = d.payload_source === "simulated" ? "simulated" : "on the rig";
  const off = Number.isFinite(typed) && Math.abs(rig - typed) > PAYLOAD_WARN_KG;
  el.classList.toggle("warn", off);
  el.textContent = `${source}: ${fmt(rig, 1)} kg · typed: ${fmt(typed, 1)} kg` +
    (off ? ` — they differ by ${fmt(Math.abs(rig - typed), 1)} kg: the controller's model would be told the typed one` : "");
}
$("#run-form").payload_kg.addEventListener("input", showRigPayload);

export async function bannerAction(action) {
  if (action === "dismiss") {
    if (pamlab.stateName === "IDLE" && !pamlab.afterReset) pamlab.awayDismissed = true;
    pamlab.afterReset = false;
    showBanner();
    return;
  }
  if (action === "move") {
    if (await moveTo(formStartDeg())) showBanner();
    return;
  }
  if (action === "reset") {
    if (await command("/api/reset", undefined, "reset: IDLE")) { pamlab.afterReset = true; showState("IDLE"); showBanner(); }
  } else if (action === "lower") {
    if (await command("/api/lower", { rate_deg_s: 5 }, "lowering to rest at 5 °/s")) { pamlab.afterReset = false; showBanner(); }
  }
}

export async function latchedCause() {
  // a panel opened on a latched arm: find who and when from the latest run's state events
  if (!LATCHED.includes(pamlab.stateName) || pamlab.stateInfo?.state === pamlab.stateName) return;
  try {
    const list = await api("/api/runs?limit=1");
    if (!list.items.length) return;
    const run = await api(`/api/runs/${list.items[0].id}`);
    const last = [...run.events].reverse().find((e) => e.kind === "state" && e.data.new === pamlab.stateName);
    if (last && !(pamlab.stateInfo?.state === pamlab.stateName)) {
      pamlab.stateInfo = { state: last.data.new, reason: last.data.reason, actor: last.actor, wall: Date.parse(last.at) / 1000 };
      showBanner();
    }
  } catch { /* the status's reason is shown meanwhile */ }
}
