// pamlab operator panel: the entry module. Status polling, tabs and start-up.
import { api, note } from "./api.js";
import { applyRole, showSignIn } from "./auth.js";
import { latchedCause, showBanner, showRigPayload } from "./banner.js";
import { loadPresets, renderGains } from "./gains.js";
import { loadRuns } from "./history.js";
import { makeLivePlots, redraw } from "./liveplots.js";
import { loadSchedules, updatePreview } from "./runform.js";
import { pamlab } from "./state.js";
import { connect, showDriver, showHealth, showState } from "./telemetry.js";
import { $, $$, fmt } from "./util.js";
import { loadUsers } from "./users.js";
import { showView3d } from "./view3d.js";
import "./estop.js"; // STOP's button and keys: nothing to import, it must only run

// ---------------------------------------------------------------- status polling

export async function pollStatus() {
  if (!pamlab.token) return;
  try {
    const s = await api("/api/status");
    const changed = !pamlab.status || pamlab.status.controller !== s.controller || JSON.stringify(pamlab.status.gains) !== JSON.stringify(s.gains);
    pamlab.status = s;
    showDriver(s.driver);
    showRigPayload();
    if (!pamlab.connected) {
      showState(s.state);
      $("#angle").textContent = fmt(s.angle_deg, 1);
      $("#pressure").textContent = fmt(s.pressure_kpa, 0);
      $("#payload").textContent = fmt(s.payload_kg, 1);
    }
    showHealth(s.loop_health);
    showBanner();
    latchedCause();
    if (changed) renderGains(s.controller, s.gains);
    await showView3d(s);
  } catch (err) {
    if (err.status !== 401) note(`status: ${err.message}`, "error");
  }
}

// ---------------------------------------------------------------- tabs and start-up
$$("#tabs button[data-view]").forEach((b) => b.addEventListener("click", () => {
  $$("#tabs button[data-view]").forEach((x) => x.classList.toggle("active", x === b));
  $$(".view").forEach((v) => { if (v.id !== "signin") v.hidden = v.id !== b.dataset.view; });
  if (b.dataset.view === "history") loadRuns();
  if (b.dataset.view === "users") loadUsers();
  if (b.dataset.view === "control") loadSchedules(); // one may have been stored meanwhile (Tuning, another panel)
}));

let started = false;
export async function start() {
  $("#signin").hidden = true;
  $("#tabs").hidden = false;
  $$("#tabs button[data-view]").forEach((x) => x.classList.toggle("active", x.dataset.view === "control"));
  $$(".view").forEach((v) => { v.hidden = v.id !== "control"; });
  applyRole();
  try {
    const list = await api("/api/controllers");
    pamlab.controllers = Object.fromEntries(list.map((c) => [c.name, c]));
  } catch (err) {
    note(err.message, "error");
    return;
  }
  if (!started) {
    started = true;
    makeLivePlots();
    requestAnimationFrame(redraw);
    setInterval(pollStatus, 1000);
  }
  connect();
  await pollStatus();
  await loadPresets();
  await loadSchedules();
  updatePreview();
}

if (pamlab.token) start(); else showSignIn();
