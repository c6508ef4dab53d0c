// pamlab operator panel: sign-in, always-visible state and STOP, the state's banner with its next steps, run
// control with the exact gains a run will use, live gains, live plots read against the run, the 3D view, and
// run history. Talks only to the pamlab API; every number shown comes from it.
"use strict";

const pamlab = (window.pamlab = {
  token: sessionStorage.getItem("pamlab-token"),
  user: JSON.parse(sessionStorage.getItem("pamlab-user") || "null"),
  ws: null,
  sessionId: null, // from the WebSocket's hello: sent with a run, so the arm holds if this panel goes away
  connected: false,
  reconnects: 0,
  samplesSeen: 0,
  controllers: {},
  presets: [],
  schedules: [], // the newest version of every stored gain schedule (GET /api/tuning/schedules)
  status: null,
  stateName: "UNKNOWN",
  stateInfo: null, // the last state change seen: {state, reason, actor, wall}
  afterReset: false, // reset out of a latched state: the next step is lowering the arm
  pending: {},
  invalid: new Set(),
  paused: false,
  run: null, // the run on the live plots: {id, startT, endT, phases, liftS}
  marks: [], // live event markers on the control clock: {t, kind, label}
  dt: 0.001,
  plots: {},
  runPlots: {},
});

const WINDOW_S = 30;
const PLOT_HEIGHT = 256; // canvas height with the x axis (about 87 px): leaves more than 160 px of data
const TOP_AXIS_PX = 34;
const LATCHED = ["HOLD", "ESTOP", "FAULT"];
const MARKED_EVENTS = ["gain_change", "controller_switched", "payload_change", "estop"];
const $ = (sel, root = document) => root.querySelector(sel);
const $$ = (sel, root = document) => [...root.querySelectorAll(sel)];
const fmt = (v, d = 1) => (v === null || v === undefined || Number.isNaN(v) ? "—" : Number(v).toFixed(d));
const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
const clock = (wallS) => new Date(wallS * 1000).toLocaleTimeString([], { hour12: false });

// the same names and units everywhere: tables, plots, the overlay
const METRICS = {
  nu: { label: "ν", unit: "rad²·s", title: "tracking-error integral (eq 15)", digits: 5 },
  omega: { label: "ω", unit: "", title: "total |curvature| of θ(t), on its 5-Hz low-pass (eq 16–17)", digits: 3 },
  j: { label: "J", unit: "", title: "combined score over the runs compared (eq 18)", digits: 3 },
  rms_error_deg: { label: "RMS error", unit: "°", digits: 2 },
  max_error_deg: { label: "max error", unit: "°", digits: 2 },
  lag_s: { label: "lag", unit: "s", digits: 2 },
  overshoot_deg: { label: "overshoot", unit: "°", digits: 2 },
  undershoot_deg: { label: "undershoot", unit: "°", digits: 2 },
  settling_time_s: { label: "settling", unit: "s", digits: 2 },
  steady_state_error_deg: { label: "steady-state error", unit: "°", digits: 2 },
};
const metricHead = (key) => {
  const m = METRICS[key];
  return `<th class="num" title="${esc(m.title || "")}" data-sort="${key}">${m.label}${m.unit ? ` [${m.unit}]` : ""}</th>`;
};

// ---------------------------------------------------------------- API
async function api(path, { method = "GET", body, form } = {}) {
  const headers = {};
  if (pamlab.token) headers.Authorization = `Bearer ${pamlab.token}`;
  let payload;
  if (form) {
    payload = new URLSearchParams(form);
  } else if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    payload = JSON.stringify(body);
  }
  const res = await fetch(path, { method, headers, body: payload });
  if (res.status === 401 && !form) signOut("signed out: the session has expired; sign in again");
  const text = await res.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!res.ok) throw Object.assign(new Error(describeError(data, res.status)), { status: res.status, data });
  return data;
}

function describeError(data, status) {
  if (data && Array.isArray(data.detail)) {
    return data.detail.map((e) => `${e.loc.filter((p) => p !== "body").join(".") || "request"}: ${e.msg}`).join("\n");
  }
  if (data && data.detail) return `${data.detail} (${status})`;
  return `HTTP ${status}`;
}

// ---------------------------------------------------------------- messages: success green, errors red, both clear
function note(text, kind = "ok") {
  const box = $("#messages");
  const el = document.createElement("div");
  el.className = `message ${kind}`;
  el.setAttribute("data-testid", `message-${kind}`);
  el.innerHTML = `<span></span><button title="dismiss" aria-label="dismiss">×</button>`;
  el.firstChild.textContent = text;
  el.lastChild.addEventListener("click", () => el.remove());
  box.appendChild(el);
  while (box.children.length > 3) box.firstChild.remove();
  setTimeout(() => el.remove(), kind === "ok" ? 5000 : 15000);
}

// ---------------------------------------------------------------- sign-in and roles
function signOut(why) {
  pamlab.token = null;
  sessionStorage.removeItem("pamlab-token");
  sessionStorage.removeItem("pamlab-user");
  const ws = pamlab.ws;
  pamlab.ws = null;
  if (ws) ws.close();
  showSignIn();
  if (why) note(why, "error");
}

function showSignIn() {
  $("#signin").hidden = false;
  $("#tabs").hidden = true;
  $("#readonly").hidden = true;
  $("#who").textContent = "";
  $$(".view").forEach((v) => { if (v.id !== "signin") v.hidden = true; });
}

$("#signin-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const fd = new FormData(ev.target);
  try {
    const t = await api("/api/auth/token", { method: "POST", form: { username: fd.get("username"), password: fd.get("password") } });
    pamlab.token = t.access_token;
    pamlab.user = { username: t.username, role: t.role };
    sessionStorage.setItem("pamlab-token", pamlab.token);
    sessionStorage.setItem("pamlab-user", JSON.stringify(pamlab.user));
    $("#signin-error").textContent = "";
    start();
  } catch (err) {
    $("#signin-error").textContent = err.message;
  }
});
$("#signout").addEventListener("click", () => signOut());

const canOperate = () => ["operator", "admin"].includes(pamlab.user?.role);
const VIEWER_TITLE = "viewer accounts may watch and press STOP only";

// which state each command is for: the button says why it is greyed out
const STATES_FOR = {
  start: ["IDLE"], "run-stop": ["RUNNING", "LOWERING", "POSITIONING"], reset: LATCHED, lower: ["IDLE", "HOLD", "RUNNING"],
  move: ["IDLE"],
};
const START_BAND_DEG = 3; // a run starts only with the arm this close to its trajectory's start (the loop's band)
const PAYLOAD_WARN_KG = 2; // the rig's payload and the typed one differ by more than this: say so

function applyRole() {
  const role = pamlab.user?.role || "viewer";
  const operate = canOperate();
  $("#who").textContent = pamlab.user ? `${pamlab.user.username} (${role})` : "";
  $("#readonly").hidden = !pamlab.user || operate;
  $$("[data-needs=operator], #gains input, #gains button, #sim-form input, #run-gains-source").forEach((el) => {
    const key = el.dataset.testid;
    const states = STATES_FOR[key];
    const inState = !states || states.includes(pamlab.stateName);
    el.disabled = !operate || !inState;
    if (!operate) el.title = VIEWER_TITLE;
    else if (!inState) el.title = `for ${states.join(" or ")}; the arm is ${pamlab.stateName}`;
    else if (el.title === VIEWER_TITLE || el.title.startsWith("for ")) el.title = el.dataset.title || "";
  });
}
$$("[title]").forEach((el) => { el.dataset.title = el.title; });

// ---------------------------------------------------------------- STOP, always
async function estop() {
  if (!pamlab.token) {
    note("Sign in first: the panel's STOP needs a signed-in user. Use the rig's hardware e-stop.", "error");
    return;
  }
  try {
    await api("/api/estop", { method: "POST" });
  } catch (err) {
    note(`STOP failed: ${err.message}. Use the rig's hardware e-stop.`, "error");
  }
}
$("#stop").addEventListener("click", estop);

const NOT_FIELDS = ["button", "checkbox", "radio", "submit", "reset", "image", "file", "color"];
function isField(el) {
  if (!el) return false;
  if (el.tagName === "INPUT") return !NOT_FIELDS.includes(el.type);
  return el.tagName === "SELECT" || el.tagName === "TEXTAREA" || el.isContentEditable;
}
// Esc in a field cancels the edit (back to the value it had on focus); anywhere else it trips the e-stop,
// as Space does outside a field. A second Esc after the cancel stops.
document.addEventListener("focusin", (ev) => { if (isField(ev.target)) ev.target.dataset.before = ev.target.value; });
document.addEventListener("keydown", (ev) => {
  const el = document.activeElement;
  if (ev.key === "Escape") {
    ev.preventDefault();
    if (isField(el)) cancelEdit(el);
    else estop();
  } else if (ev.key === " " && !isField(el)) {
    ev.preventDefault();
    estop();
  }
});
// a focused button would take the Space's keyup as a click: Space is STOP here, nothing else
document.addEventListener("keyup", (ev) => { if (ev.key === " " && !isField(document.activeElement)) ev.preventDefault(); });

function cancelEdit(el) {
  if (el.dataset.before !== undefined) el.value = el.dataset.before;
  const row = el.closest(".gain");
  if (row) clearFieldError(row);
  el.blur();
}

// ---------------------------------------------------------------- live telemetry
// How the telemetry WebSocket signs in. Only this function knows.
async function telemetrySocketUrl() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  // a single-use ticket: the bearer token itself never rides in a URL (URLs end up in access logs)
  const { ticket } = await api("/api/ws-ticket", { method: "POST" });
  return `${proto}://${location.host}/ws/telemetry?ticket=${encodeURIComponent(ticket)}&rate_hz=50`;
}

async function connect() {
  if (!pamlab.token) return;
  let ws;
  try {
    ws = new WebSocket(await telemetrySocketUrl());
  } catch (err) {
    setLink(false);
    setTimeout(connect, 2000);
    return;
  }
  pamlab.ws = ws;
  ws.onopen = () => { ws.send(JSON.stringify({ token: pamlab.token })); setLink(true); };
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = () => {
    if (pamlab.ws !== ws) return;
    setLink(false);
    pamlab.sessionId = null;
    if (pamlab.token) {
      pamlab.reconnects += 1;
      setTimeout(connect, Math.min(500 * pamlab.reconnects, 3000));
    }
  };
}

function setLink(up) {
  pamlab.connected = up;
  const el = $("#link");
  el.className = `link ${up ? "link-up" : "link-down"}`;
  el.textContent = up ? (pamlab.reconnects ? "live (reconnected)" : "live") : "connection lost — reconnecting…";
  if (up) pamlab.reconnects = 0;
}

function onMessage(msg) {
  if (msg.type === "hello") {
    pamlab.sessionId = msg.session_id;
  } else if (msg.type === "telemetry") {
    for (const s of msg.samples) addSample(s);
    showState(msg.samples[msg.samples.length - 1].state); // at once; the readouts follow in the next frame
  } else if (msg.type === "health") {
    showHealth(msg.loop);
  } else if (msg.type === "driver") {
    showDriver(msg.info);
  } else if (msg.type === "ack") {
    if (msg.applied && msg.applied.gains) showApplied(msg.applied.controller, msg.applied.gains, msg.seq);
  } else if (msg.type === "event") {
    onEvent(msg);
  }
}

function onEvent(e) {
  if (e.kind === "state") {
    pamlab.stateInfo = { state: e.data.new, reason: e.data.reason || "", actor: e.actor, wall: e.wall };
    if (e.data.new !== "IDLE") pamlab.afterReset = false;
    if (LATCHED.includes(e.data.old) && e.data.new === "IDLE") pamlab.afterReset = true;
    showBanner();
  } else if (e.kind === "control_lost" || e.kind === "control_restarted") {
    pamlab.stateInfo = { state: "FAULT", reason: e.data.reason || e.kind, actor: e.actor, wall: e.wall };
    note(`${e.kind.replace("_", " ")}: ${e.data.reason || ""}`, e.kind === "control_lost" ? "error" : "ok");
    showBanner();
  } else if (e.kind === "run_started" && pamlab.run && pamlab.run.id === e.run_id) {
    pamlab.run.startT = controlTime(e.tick); // the exact start, not the first sample this panel saw
  }
  const marked = MARKED_EVENTS.includes(e.kind) || (e.kind === "state" && LATCHED.includes(e.data.new));
  if (marked) pamlab.marks.push({ t: controlTime(e.tick), kind: e.kind, label: eventLabel(e) });
  addLiveEvent(e);
}

// ticks to the control clock of the samples (t), from the latest sample
let lastSample = null;
function controlTime(tick) {
  if (!lastSample || tick === null || tick === undefined) return lastSample ? lastSample.t : 0;
  return lastSample.t + (tick - lastSample.tick) * pamlab.dt;
}

function addLiveEvent(e) {
  if (["ready"].includes(e.kind)) return;
  const list = $("#live-events");
  const li = document.createElement("li");
  li.innerHTML = `<span class="t">${clock(e.wall ?? Date.now() / 1000)}</span><span class="kind k-${esc(e.kind)}"></span><span class="detail"></span>`;
  li.children[1].textContent = eventKind(e);
  li.children[2].textContent = eventLabel(e);
  list.prepend(li);
  while (list.children.length > 80) list.lastChild.remove();
}

function showState(state) {
  if (state === pamlab.stateName) return;
  pamlab.stateName = state;
  const el = $("#state");
  el.textContent = state;
  el.className = `state state-${state}`;
  if (["RUNNING", "LOWERING", "POSITIONING"].includes(state)) pamlab.afterReset = false;
  pamlab.awayDismissed = false; // a dismissed "away from the start" banner comes back after the next motion
  applyRole();
  showBanner();
}

function showHealth(h) {
  if (!h || !h.period_error_ms) return;
  $("#loop").textContent = `${fmt(h.rate_hz, 0)} Hz · p99 ${fmt(h.period_error_ms.p99, 2)} ms · ${h.overruns} overruns`;
}

function showDriver(d) {
  if (!d || !d.name) return;
  const parts = [d.name, d.address, d.link];
  if (d.rtt_p99_ms !== undefined && d.rtt_p99_ms !== null) parts.push(`rtt p99 ${fmt(d.rtt_p99_ms, 2)} ms`);
  if (d.stale_reads !== undefined) parts.push(`${d.stale_reads} stale`);
  const el = $("#driver");
  el.textContent = parts.filter((p) => p !== undefined && p !== null).join(" · ");
  el.classList.toggle("bad", d.link !== undefined && d.link !== "up");
}

function showRunClock(s) {
  const run = pamlab.run;
  const el = $("#run-clock");
  if (!run || run.endT !== null || s.run_id !== run.id) { el.textContent = ""; return; }
  const since = s.t - run.startT;
  el.textContent = `run ${run.id} · ${fmt(since, 1)} s` + (run.liftS !== null ? ` · lift ${since >= run.liftS ? "+" : ""}${fmt(since - run.liftS, 1)} s` : "");
}

// ---------------------------------------------------------------- the state's banner: what happened, what next
let bannerKey = "";
function showBanner() {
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
function aboveRest() {
  const rest = Number($("#run-form").rest_angle_deg.value) || 10;
  return !lastSample || lastSample.angle_deg === null || lastSample.angle_deg > rest + 2;
}

// the angle the run form's trajectory starts at
function formStartDeg() {
  const spec = trajectorySpec($("#run-form"));
  if (spec.kind === "steps") return spec.initial_angle_deg;
  if (spec.kind === "waypoints") return spec.points.length ? spec.points[0].angle_deg : NaN;
  return spec.rest_angle_deg;
}

function lastAngle() {
  const a = lastSample?.angle_deg ?? pamlab.status?.angle_deg;
  return a === undefined ? null : a;
}

function awayFromStart() {
  const angle = lastAngle();
  const start = formStartDeg();
  return angle !== null && Number.isFinite(start) && Math.abs(angle - start) > START_BAND_DEG;
}

async function moveTo(angle) {
  return command("/api/move", { angle_deg: angle, rate_deg_s: 5 }, `moving to ${fmt(angle, 1)}° at 5 °/s`);
}

// the payload the rig says is on the arm (simulated, emulated, a load cell) beside the one typed for the run
function showRigPayload() {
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

async function bannerAction(action) {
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

async function latchedCause() {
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

// ---------------------------------------------------------------- plots (uPlot), read against the run
// Overlay of a plot: the run's phases shaded behind the data, events as labelled lines over it, and a note
// when there is nothing to show. source() gives {phases: [{name, start, end}], marks: [{x, kind, label}], empty}.
function runOverlay(source) {
  const px = devicePixelRatio || 1;
  return {
    hooks: {
      drawClear: [(u) => {
        const { phases } = source();
        const ctx = u.ctx;
        ctx.save();
        ctx.font = `${10 * px}px sans-serif`;
        phases.forEach((p, i) => {
          const x0 = Math.max(u.bbox.left, u.valToPos(p.start, "x", true));
          const x1 = Math.min(u.bbox.left + u.bbox.width, u.valToPos(p.end, "x", true));
          if (!(x1 > x0)) return;
          ctx.fillStyle = i % 2 ? "rgba(35,96,184,0.07)" : "rgba(35,96,184,0.13)";
          ctx.fillRect(x0, u.bbox.top, x1 - x0, u.bbox.height);
          ctx.fillStyle = "rgba(29,35,48,0.55)";
          if (x1 - x0 > 30 * px) ctx.fillText(p.name.replace("_", " "), x0 + 3 * px, u.bbox.top + u.bbox.height - 4 * px);
        });
        ctx.restore();
      }],
      draw: [(u) => {
        const { marks, empty } = source();
        const ctx = u.ctx;
        ctx.save();
        ctx.font = `${11 * px}px sans-serif`;
        let row = 0;
        for (const m of marks) {
          const x = u.valToPos(m.x, "x", true);
          if (!(x >= u.bbox.left && x <= u.bbox.left + u.bbox.width)) continue;
          ctx.strokeStyle = ctx.fillStyle = m.kind === "gain_change" || m.kind === "controller_switched" ? "#b45f00"
            : m.kind === "payload_change" ? "#2a7" : "#c8101e";
          ctx.setLineDash([4 * px, 3 * px]);
          ctx.lineWidth = 1.5 * px;
          ctx.beginPath(); ctx.moveTo(x, u.bbox.top); ctx.lineTo(x, u.bbox.top + u.bbox.height); ctx.stroke();
          ctx.fillText(m.label, x + 4 * px, u.bbox.top + (12 + 13 * (row++ % 3)) * px);
        }
        if (empty) {
          ctx.fillStyle = "#667";
          ctx.textAlign = "center";
          ctx.fillText(empty, u.bbox.left + u.bbox.width / 2, u.bbox.top + u.bbox.height / 2);
        }
        ctx.restore();
      }],
    },
  };
}

// y ranges that stay put when idle: a plot of nothing still shows the span the signal lives in
const span = (lo, hi) => (_u, min, max) => [Math.min(lo, min ?? lo), Math.max(hi, max ?? hi)];
const symmetric = (least) => (_u, min, max) => { const m = Math.max(least, Math.abs(min ?? 0), Math.abs(max ?? 0)); return [-m, m]; };

function makePlot(el, { title, yLabel, series, range, key, source, height = PLOT_HEIGHT, xLabel = "t [s]", topAxis }) {
  const axes = [{ label: xLabel, labelSize: 20 }, { label: yLabel, labelSize: 20, size: 54 }];
  if (topAxis) {
    axes.push({ scale: "x", side: 0, label: topAxis.label, labelSize: 18, size: TOP_AXIS_PX, values: topAxis.values, grid: { show: false } });
    height += TOP_AXIS_PX;
  }
  const opts = {
    title,
    width: el.clientWidth || 600,
    height,
    scales: { x: { time: false }, y: { range } },
    axes,
    series: [
      { label: "t", value: (_u, v) => (v === null || v === undefined ? "—" : `${v.toFixed(2)} s`) },
      ...series.map(([label, stroke, dash, digits = 2]) => ({
        label, stroke, width: 1.5, dash, spanGaps: false,
        value: (_u, v) => (v === null || v === undefined ? "—" : v.toFixed(digits)),
      })),
    ],
    cursor: { sync: { key, setSeries: true }, drag: { x: true, y: false } },
    legend: { live: true },
    plugins: [runOverlay(source)],
  };
  const plot = new uPlot(opts, [[], ...series.map(() => [])], el);
  new ResizeObserver(() => { if (el.clientWidth) plot.setSize({ width: el.clientWidth, height }); }).observe(el);
  return plot;
}

// the live plots' time: since the run's start while a run is on the plots, else seconds before now
const live = { t: [], angle: [], angleD: [], p: [], pD: [], u: [], uff: [], ufb: [], err: [] };

function liveOrigin() {
  const run = pamlab.run;
  const latest = live.t.length ? live.t[live.t.length - 1] : 0;
  if (run && (run.endT === null || run.endT > latest - WINDOW_S)) return { t0: run.startT, run };
  return { t0: latest, run: null };
}

function liveSource(emptyWhenNoReference) {
  return () => {
    const { t0, run } = liveOrigin();
    const phases = run ? run.phases.map((p) => ({ name: p.name, start: p.start_s, end: p.end_s })) : [];
    const marks = pamlab.marks.map((m) => ({ x: m.t - t0, kind: m.kind, label: m.label }));
    let empty = null;
    if (emptyWhenNoReference && !live.err.some((v) => v !== null)) empty = "no reference outside a run: nothing to track";
    return { phases, marks, empty };
  };
}

const sinceLift = (liftS) => (_u, ticks) => ticks.map((v) => (liftS === null || liftS === undefined ? "" : (v - liftS).toFixed(0)));

function makeLivePlots() {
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

function addSample(s) {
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

function trackRun(s) {
  const run = pamlab.run;
  if (s.run_id > 0 && (!run || run.id !== s.run_id)) {
    pamlab.run = { id: s.run_id, startT: s.t, endT: null, phases: [], liftS: null };
    loadRunPhases(pamlab.run);
  } else if (run && run.endT === null && s.run_id !== run.id) {
    run.endT = s.t;
  }
}

async function phasesOf(trajectory) {
  const p = await api("/api/trajectory/preview", { method: "POST", body: { trajectory, rate_hz: 1 } });
  return p.phases;
}

async function loadRunPhases(run) {
  try {
    const record = await api(`/api/runs/${run.id}`);
    run.phases = await phasesOf(record.trajectory);
    const lift = run.phases.find((p) => p.name === "lift");
    run.liftS = lift ? lift.start_s : null;
  } catch { /* the plots go on without phases */ }
}

let lastDraw = 0;
// Readouts and plots are redrawn from animation frames, never per message: in a browser without a GPU each
// change of the page costs a layout and a raster, and at the telemetry's 50 Hz the readouts alone took
// about 40 % of a core (headless Chromium, measured), beside the control loop on the same two cores.
const READOUT_MS = 100;
const PLOT_MS = 66;
let lastReadout = 0;
let readoutSample = null;
let drawnSamples = 0;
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

function redraw(now) {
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

// ---------------------------------------------------------------- run control
function trajectorySpec(form) {
  const f = new FormData(form);
  const kind = f.get("kind");
  const num = (k) => Number(f.get(k));
  const pairs = (k) => String(f.get(k)).split(",").filter((x) => x.trim()).map((x) => {
    const [t, a] = x.split(":").map(Number);
    return { time_s: t, angle_deg: a };
  });
  if (kind === "steps") return { kind, initial_angle_deg: num("initial_angle_deg"), steps: pairs("steps"), ramp_s: num("ramp_s"), duration_s: num("duration_s") };
  if (kind === "waypoints") return { kind, points: pairs("points"), shape: f.get("shape"), hold_after_s: num("hold_after_s") };
  const spec = { kind, shape: f.get("shape") };
  for (const k of ["rest_angle_deg", "hold_angle_deg", "rest_s", "lift_s", "hold_s", "return_s", "final_rest_s"]) spec[k] = num(k);
  return spec;
}

let previewPlot = null;
let previewPhases = [];
async function updatePreview() {
  const form = $("#run-form");
  $$(".kind", form).forEach((el) => { el.hidden = !el.classList.contains(`kind-${form.kind.value}`); });
  $(".shape", form).hidden = form.kind.value === "steps";
  try {
    const p = await api("/api/trajectory/preview", { method: "POST", body: { trajectory: trajectorySpec(form) } });
    previewPhases = p.phases.map((ph) => ({ name: ph.name, start: ph.start_s, end: ph.end_s }));
    const title = `θd preview · ${p.duration_s} s · peak ${fmt(p.peak_rate_deg_s, 1)} °/s`;
    if (!previewPlot) {
      previewPlot = makePlot($("#preview"), {
        title, yLabel: "θd [°]", range: span(0, 100), key: "preview", height: 190, series: [["θd", "#2360b8"]],
        source: () => ({ phases: previewPhases, marks: [], empty: null }),
      });
    }
    previewPlot.setData([p.t_s, p.angle_deg]);
    previewPlot.root.querySelector(".u-title").textContent = title;
    $("#run-error").textContent = "";
  } catch (err) {
    $("#run-error").textContent = err.message;
  }
}
$("#run-form").addEventListener("input", debounce(updatePreview, 250));

// ---- the gains a run will use: shown and sent, never left to the server's defaults
function defaultsOf(controller) {
  const schema = pamlab.controllers[controller];
  return schema ? Object.fromEntries(Object.entries(schema.gains).map(([k, info]) => [k, info.default])) : {};
}

function runGainSources(controller) {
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

async function loadSchedules() {
  try {
    pamlab.schedules = await api("/api/tuning/schedules");
  } catch (err) {
    if (err.status !== 401) note(`gain schedules: ${err.message}`, "error");
  }
  refreshRunGains();
}
pamlab.loadSchedules = loadSchedules; // the Tuning view calls it after it stores one

const hasFeedforward = (controller) => controller.startsWith("ff");

// what the payload option does in this run, in words: the feedforward's payload and a schedule's
function payloadNote(controller, chosen, typedKg, feed) {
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

function renderSchedule(schedule, controller) {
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

const chosenSource = {}; // controller -> the source the operator picked for it
let runGainsKey = "";
function currentRunGains() {
  const controller = $("#run-form").controller.value;
  const sources = runGainSources(controller);
  // the active values if this is the active controller, else the newest preset of it, else its defaults
  return sources.find((s) => s.key === chosenSource[controller]) || sources[0];
}

function refreshRunGains() {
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
const gainText = (v) => (v === null || v === undefined ? "off" : String(Number(Number(v).toPrecision(6))));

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

async function command(path, body, done) {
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

// ---------------------------------------------------------------- live gains
function gainStep(info) {
  const range = (Number.isFinite(info.max) ? info.max : 5) - info.min;
  const raw = range / 200;
  const mag = 10 ** Math.floor(Math.log10(raw));
  return [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw);
}

const round6 = (v) => Number(Number(v).toFixed(6));

function renderGains(name, applied) {
  const box = $("#gains");
  const schema = pamlab.controllers[name];
  $("#gains-controller").textContent = name;
  if (document.activeElement !== $("#switch-to")) $("#switch-to").value = name;
  if (!schema) return;
  if (box.dataset.controller !== name) {
    box.dataset.controller = name;
    box.innerHTML = "";
    pamlab.pending = {};
    pamlab.invalid.clear();
    for (const [gain, info] of Object.entries(schema.gains)) box.appendChild(gainRow(gain, info));
  }
  for (const row of $$(".gain", box)) {
    const gain = row.dataset.gain;
    const value = applied[gain] ?? null;
    row.dataset.applied = value === null ? "off" : value;
    if (!(gain in pamlab.pending) && !pamlab.invalid.has(gain)) showValue(row, value);
    markPending(row, gain);
  }
  applyRole();
  refreshRunGains();
}

// a gain that is a switch (0 or 1, its doc says what 1 does): the schema has no flag for it yet
const isSwitch = (info) => info.min === 0 && info.max === 1 && info.unit === "-" && /^1:/.test(info.doc);

function switchRow(gain, info) {
  const row = document.createElement("div");
  row.className = "gain switch";
  row.dataset.gain = gain;
  row.innerHTML = `<span class="name" title="${esc(info.doc)}">${esc(gain)}</span>
    <label class="toggle"><input type="checkbox" data-testid="toggle-${esc(gain)}"> ${esc(info.doc.replace(/^1:\s*/, ""))}</label>
    <span class="applied" data-testid="applied-${esc(gain)}"></span>`;
  const toggle = $("input", row);
  toggle.addEventListener("change", () => {
    pamlab.pending[gain] = toggle.checked ? 1 : 0;
    markPending(row, gain);
    refreshRunGains();
  });
  return row;
}

function gainRow(gain, info) {
  if (isSwitch(info)) return switchRow(gain, info);
  const step = gainStep(info);
  const sliderMax = Number.isFinite(info.max) ? info.max : 5;
  const bounds = `${info.min} … ${Number.isFinite(info.max) ? info.max : "∞"}${info.unit ? ` ${info.unit}` : ""}`;
  const row = document.createElement("div");
  row.className = "gain";
  row.dataset.gain = gain;
  row.innerHTML = `<span class="name" title="${esc(info.doc)} (${esc(bounds)})">${esc(gain)} <small>${esc(info.unit)}</small></span>
    <input type="range" min="${info.min}" max="${sliderMax}" step="${step}" aria-label="${esc(gain)}">
    <input type="number" step="${step}" data-testid="gain-${esc(gain)}" title="${esc(bounds)}">
    <button class="minus" title="−${step}">−</button>
    <button class="plus" title="+${step}">+</button>
    <span class="applied" data-testid="applied-${esc(gain)}"></span>
    <span class="field-error" data-testid="error-${esc(gain)}"></span>`;
  $$("[title]", row).forEach((el) => { el.dataset.title = el.title; });
  if (info.off_at_inf) {
    // a limit that can be off: a toggle, not a magic number
    const toggle = document.createElement("label");
    toggle.className = "toggle";
    toggle.innerHTML = `<input type="checkbox" data-testid="toggle-${esc(gain)}"> on`;
    row.querySelector(".name").appendChild(toggle);
  }
  const [range, number] = $$("input[type=range], input[type=number]", row);
  const toggle = $("input[type=checkbox]", row);
  const propose = (raw, viaSlider = false) => {
    const v = Number(raw);
    if (raw === "" || !Number.isFinite(v)) return fieldError(row, gain, `${gain}: enter a number (${bounds})`);
    if (v < info.min || v > info.max || (viaSlider && v > sliderMax)) {
      return fieldError(row, gain, `${gain} ${v} refused: allowed ${bounds}`);
    }
    clearFieldError(row);
    pamlab.pending[gain] = round6(v);
    range.value = number.value = round6(v);
    markPending(row, gain);
    refreshRunGains();
  };
  range.addEventListener("input", () => propose(range.value, true));
  number.addEventListener("change", () => propose(number.value));
  $(".minus", row).addEventListener("click", () => propose(round6(Number(number.value) - step)));
  $(".plus", row).addEventListener("click", () => propose(round6(Number(number.value) + step)));
  if (toggle) {
    toggle.addEventListener("change", () => {
      if (!toggle.checked) {
        clearFieldError(row);
        pamlab.pending[gain] = null;
        row.classList.add("off");
        markPending(row, gain);
        refreshRunGains();
      } else {
        row.classList.remove("off");
        const v = Number(number.value);
        propose(number.value !== "" && Number.isFinite(v) ? v : sliderMax);
      }
    });
  }
  return row;
}

function showValue(row, value) {
  if (row.classList.contains("switch")) { $("input", row).checked = Number(value) === 1; return; }
  const [range, number] = $$("input[type=range], input[type=number]", row);
  const toggle = $("input[type=checkbox]", row);
  if (toggle) toggle.checked = value !== null;
  row.classList.toggle("off", value === null);
  if (value !== null) range.value = number.value = value;
}

function fieldError(row, gain, text) {
  pamlab.invalid.add(gain);
  $("input[type=number]", row).classList.add("invalid");
  $(".field-error", row).textContent = text;
}

function clearFieldError(row) {
  pamlab.invalid.delete(row.dataset.gain);
  if (row.classList.contains("switch")) return;
  $("input[type=number]", row).classList.remove("invalid");
  $(".field-error", row).textContent = "";
}

function markPending(row, gain) {
  const applied = row.dataset.applied;
  const pending = gain in pamlab.pending ? (pamlab.pending[gain] === null ? "off" : pamlab.pending[gain]) : undefined;
  const differs = pending !== undefined && String(pending) !== String(applied);
  if (pending !== undefined && !differs) delete pamlab.pending[gain];
  row.classList.toggle("pending", differs);
  $(".applied", row).textContent = differs ? `pending ${pending} · applied ${applied}` : `applied ${applied}`;
}

function showApplied(controller, gains, seq) {
  for (const [k, v] of Object.entries(gains)) {
    if (k in pamlab.pending && String(pamlab.pending[k]) === String(v)) delete pamlab.pending[k];
  }
  pamlab.status = { ...(pamlab.status || {}), controller, gains };
  $("#gains-seq").textContent = `ack seq ${seq}`;
  renderGains(controller, gains);
}

function discardPending() {
  pamlab.pending = {};
  for (const row of $$("#gains .gain")) {
    clearFieldError(row);
    const applied = row.dataset.applied;
    showValue(row, applied === "off" ? null : Number(applied));
    markPending(row, row.dataset.gain);
  }
  refreshRunGains();
}
$("#discard-gains").addEventListener("click", discardPending);

$("#apply-gains").addEventListener("click", async () => {
  if (pamlab.invalid.size) { $("#gains-error").textContent = `fix the fields marked red first: ${[...pamlab.invalid].join(", ")}`; return; }
  const changes = { ...pamlab.pending };
  if (!Object.keys(changes).length) { $("#gains-error").textContent = "nothing changed"; return; }
  try {
    const ack = await api("/api/controller/gains", { method: "PATCH", body: { gains: changes } });
    $("#gains-error").textContent = "";
    showApplied(ack.applied.controller, ack.applied.gains, ack.seq);
    note(`gains applied to ${ack.applied.controller}: ${Object.entries(changes).map(([k, v]) => `${k} ${gainText(v)}`).join(", ")}`, "ok");
  } catch (err) {
    $("#gains-error").textContent = err.message;
  }
});

$("#switch").addEventListener("click", async () => {
  const controller = $("#switch-to").value;
  try {
    const ack = await api("/api/controller", { method: "PUT", body: { controller, gains: {} } });
    pamlab.pending = {};
    showApplied(ack.applied.controller, ack.applied.gains, ack.seq);
    note(`switched to ${controller} with its defaults`, "ok");
  } catch (err) {
    $("#gains-error").textContent = err.message;
  }
});

async function loadPresets() {
  pamlab.presets = await api("/api/presets");
  const chosen = $("#presets").value;
  $("#presets").innerHTML = pamlab.presets.map((p) => `<option value="${p.id}">${esc(p.name)} (${esc(p.controller)})</option>`).join("");
  if (chosen) $("#presets").value = chosen;
  refreshRunGains();
}
$("#save-preset").addEventListener("click", async () => {
  const name = $("#preset-name").value.trim();
  const controller = pamlab.status?.controller;
  try {
    await api("/api/presets", { method: "PUT", body: { name, controller, gains: { ...pamlab.status.gains } } });
    await loadPresets();
    $("#gains-error").textContent = "";
    const left = Object.keys(pamlab.pending).length ? " (pending changes not included)" : "";
    note(`preset “${name}” saved: the applied gains of ${controller}${left}`, "ok");
  } catch (err) {
    $("#gains-error").textContent = err.message;
  }
});
$("#load-preset").addEventListener("click", async () => {
  const preset = pamlab.presets.find((p) => String(p.id) === $("#presets").value);
  if (!preset) return;
  try {
    const ack = await api("/api/controller", { method: "PUT", body: { controller: preset.controller, gains: preset.gains } });
    pamlab.pending = {};
    showApplied(ack.applied.controller, ack.applied.gains, ack.seq);
    note(`preset “${preset.name}” loaded: ${preset.controller} is active with it`, "ok");
  } catch (err) {
    $("#gains-error").textContent = err.message;
  }
});

// ---------------------------------------------------------------- the 3D view
// the 3D view is served by the web process at /view3d/, signed in by a cookie this call sets
async function view3dUrl(status) {
  if (!status.viser_port) return null;
  const view = await api("/api/view3d/session", { method: "POST" });
  return view.path;
}

// A browser that draws WebGL on the CPU (no GPU, or a software rasteriser) spends a core or more on the 3D
// view's frames, beside the control loop on the rig PC (headless Chromium: about 0.9 core, measured). There it
// starts paused and says why; the operator's own choice, either way, is remembered.
const VIEW3D_KEY = "pamlab.view3d";
function webglInSoftware() {
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    if (!gl) return true;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const renderer = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return /swiftshader|llvmpipe|softpipe|software/i.test(renderer);
  } catch {
    return true;
  }
}
const view3d = { software: null, loaded: false };
function view3dWanted() {
  const chosen = localStorage.getItem(VIEW3D_KEY);
  if (chosen === "on" || chosen === "off") return chosen === "on";
  if (view3d.software === null) view3d.software = webglInSoftware();
  return !view3d.software;
}
async function showView3d(status) {
  const frame = $("#view3d");
  const wanted = view3dWanted();
  $("#view3d-toggle").textContent = wanted ? "Hide" : "Show";
  const note3d = $("#view3d-note");
  note3d.hidden = wanted;
  note3d.textContent = !status.viser_port ? "The 3D view is off in this service (PAMLAB_VISER_PORT=0)."
    : view3d.software && localStorage.getItem(VIEW3D_KEY) === null
      ? "Paused: this browser draws 3D without a GPU, which would take about a core from the rig PC. Show starts it."
      : "Hidden. Show starts it again.";
  frame.hidden = !wanted;
  if (wanted && !view3d.loaded) {
    const url = await view3dUrl(status);
    if (url) { frame.src = url; view3d.loaded = true; }
  } else if (!wanted && view3d.loaded) {
    frame.removeAttribute("src");
    view3d.loaded = false;
  }
}
$("#view3d-toggle").addEventListener("click", () => {
  localStorage.setItem(VIEW3D_KEY, view3dWanted() ? "off" : "on");
  if (pamlab.status) showView3d(pamlab.status);
});

// ---------------------------------------------------------------- status polling

async function pollStatus() {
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

// ---------------------------------------------------------------- history
let runsCache = [];
let sortKey = "id";
let sortDir = -1;

const RUN_COLUMNS = [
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
  ["operator", "operator", "text", (r) => esc(r.operator)],
];
$("#runs thead").innerHTML = `<tr><th class="pick"></th>${RUN_COLUMNS.map(([key, label, cls]) =>
  (label ? `<th class="${cls}" data-sort="${key}">${label}</th>` : metricHead(key))).join("")}</tr>`;

async function loadRuns() {
  const f = new FormData($("#filters"));
  const q = new URLSearchParams({ limit: "200" });
  for (const [k, v] of f.entries()) if (v !== "") q.set(k, v);
  const list = await api(`/api/runs?${q}`);
  runsCache = list.items;
  renderRuns();
}

function metricOf(run, key) {
  if (run.metrics && key in run.metrics) return run.metrics[key];
  return run[key];
}

function renderRuns() {
  const rows = [...runsCache].sort((a, b) => {
    const x = metricOf(a, sortKey), y = metricOf(b, sortKey);
    return (x > y ? 1 : x < y ? -1 : 0) * sortDir;
  });
  $("#runs tbody").innerHTML = rows.map((r) => `<tr data-id="${r.id}"><td class="pick"><input type="checkbox" class="pick" data-id="${r.id}"></td>` +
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

function eventKind(e) {
  if (e.kind === "state") return e.data.new;
  return e.kind.replace(/_/g, " ");
}

function eventLabel(e) {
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

function runMarks(events) {
  return events.filter((e) => e.t_s !== null && e.t_s !== undefined &&
      (MARKED_EVENTS.includes(e.kind) || (e.kind === "state" && LATCHED.includes(e.data.new))))
    .map((e) => ({ x: e.t_s, kind: e.kind === "state" ? e.data.new : e.kind, label: `${eventKind(e)} ${eventLabel(e)}` }));
}

// the gains a run ran with: as the loop reported them at the start, else as the run was asked for
function runGainsUsed(run) {
  const started = run.events.find((e) => e.kind === "run_started" && e.data && e.data.gains);
  const moves = run.events.filter((e) => e.kind === "schedule_move").length;
  const moved = !run.schedule ? ""
    : moves ? `; then moved by its schedule ${moves} time${moves > 1 ? "s" : ""} (see the events)`
      : "; its schedule did not move them in this run";
  return started ? { gains: started.data.gains, from: `as the control loop applied them at the start${moved}` }
    : { gains: run.gains || {}, from: `as requested (no start record)${moved}` };
}

// the run's payload options as its record keeps them: a schedule (name and the version it resolved to), the estimate
function runOptions(run) {
  const gains = run.schedule ? `gains: schedule “${run.schedule.name}” v${run.schedule.version}, following the payload`
    : "gains: fixed for the run (no schedule)";
  const payload = run.feed_payload_estimate ? `payload: the online estimate (typed ${fmt(run.payload_kg, 1)} kg)`
    : `payload: the typed ${fmt(run.payload_kg, 1)} kg (no online estimate)`;
  return `${gains} · ${payload}`;
}

async function openRun(id) {
  const [run, tel] = await Promise.all([api(`/api/runs/${id}`), api(`/api/runs/${id}/telemetry?every=10`)]);
  $("#run-page").hidden = false;
  $("#overlay-page").hidden = true;
  $("#run-page").dataset.id = id;
  $("#run-title").textContent = `Run ${run.id} · ${run.controller} · ${run.payload_kg} kg · ${run.status}` +
    (run.status_reason ? ` (${run.status_reason})` : "") + ` · ${run.sample_count} samples`;
  $("#run-options").textContent = runOptions(run);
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
  const m = run.metrics || {};
  const keys = ["nu", "omega", "rms_error_deg", "max_error_deg", "lag_s", "overshoot_deg", "undershoot_deg", "settling_time_s", "steady_state_error_deg"];
  const rows = [["whole run", m], ...Object.entries(m.phases || {}).map(([name, s]) => [name.replace("_", " "), s])];
  $("#run-metrics").innerHTML = `<tr><th class="text">phase</th>${keys.map(metricHead).join("")}</tr>` +
    rows.map(([name, s]) => `<tr><td class="text">${esc(name)}</td>${keys.map((k) => `<td class="num">${fmt(s[k], METRICS[k].digits)}</td>`).join("")}</tr>`).join("");
  $("#run-events").innerHTML = run.events.map((e) => `<li><span class="t">${fmt(e.t_s, 2)} s</span>` +
    `<span class="kind k-${esc(e.kind === "state" ? e.data.new : e.kind)}">${esc(eventKind(e))}</span>${esc(eventLabel(e))}</li>`).join("");
}

async function download(format) {
  const id = $("#run-page").dataset.id;
  const res = await fetch(`/api/runs/${id}/telemetry?format=${format}`, { headers: { Authorization: `Bearer ${pamlab.token}` } });
  if (!res.ok) { note(`export failed: HTTP ${res.status}`, "error"); return; }
  const url = URL.createObjectURL(await res.blob());
  const a = Object.assign(document.createElement("a"), { href: url, download: `run-${id}.${format}` });
  a.click();
  URL.revokeObjectURL(url);
}
$("#export-csv").addEventListener("click", () => download("csv"));
$("#export-mcap").addEventListener("click", () => download("mcap"));

let overlayPlot = null;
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

// ---------------------------------------------------------------- tabs and start-up
$$("#tabs button[data-view]").forEach((b) => b.addEventListener("click", () => {
  $$("#tabs button[data-view]").forEach((x) => x.classList.toggle("active", x === b));
  $$(".view").forEach((v) => { if (v.id !== "signin") v.hidden = v.id !== b.dataset.view; });
  if (b.dataset.view === "history") loadRuns();
  if (b.dataset.view === "control") loadSchedules(); // one may have been stored meanwhile (Tuning, another panel)
}));

function debounce(fn, ms) {
  let t;
  return (...a) => { clearTimeout(t); t = setTimeout(() => fn(...a), ms); };
}

let started = false;
async function start() {
  $("#signin").hidden = true;
  $("#tabs").hidden = false;
  $$("#tabs button[data-view]").forEach((x) => x.classList.toggle("active", x.dataset.view === "control"));
  $("#control").hidden = false;
  $("#history").hidden = true;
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
