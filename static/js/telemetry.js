// The telemetry WebSocket: samples, state, loop health, driver, acks and events.
import { api, note } from "./api.js";
import { applyRole } from "./auth.js";
import { showBanner } from "./banner.js";
import { showApplied } from "./gains.js";
import { eventKind, eventLabel } from "./history.js";
import { addSample, controlTime } from "./live.js";
import { LATE_S, showAge } from "./liveplots.js";
import { LATCHED, MARKED_EVENTS, pamlab } from "./state.js";
import { $, clock, esc, fmt } from "./util.js";

// ---------------------------------------------------------------- live telemetry
// How the telemetry WebSocket signs in. Only this function knows.
export async function telemetrySocketUrl() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  // a single-use ticket: the bearer token itself never rides in a URL (URLs end up in access logs)
  const { ticket } = await api("/api/ws-ticket", { method: "POST" });
  return `${proto}://${location.host}/ws/telemetry?ticket=${encodeURIComponent(ticket)}&rate_hz=50`;
}

export async function connect() {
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

export function setLink(up) {
  pamlab.connected = up;
  const el = $("#link");
  el.className = `link ${up ? "link-up" : "link-down"}`;
  el.textContent = up ? (pamlab.reconnects ? "live (reconnected)" : "live") : "connection lost — reconnecting…";
  if (up) showAge();
  if (up) pamlab.reconnects = 0;
}

export function onMessage(msg) {
  if (msg.type === "hello") {
    pamlab.sessionId = msg.session_id;
  } else if (msg.type === "telemetry") {
    // behind the arm (the page did not keep up with its messages): the newest sample only, the rest dropped
    const newest = msg.samples[msg.samples.length - 1];
    if (Number.isFinite(newest.wall) && Date.now() / 1000 - newest.wall > LATE_S) {
      pamlab.samplesDropped += msg.samples.length - 1;
      addSample(newest);
    } else {
      for (const s of msg.samples) addSample(s);
    }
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

export function onEvent(e) {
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


export function addLiveEvent(e) {
  if (["ready"].includes(e.kind)) return;
  const list = $("#live-events");
  const li = document.createElement("li");
  li.innerHTML = `<span class="t">${clock(e.wall ?? Date.now() / 1000)}</span><span class="kind k-${esc(e.kind)}"></span><span class="detail"></span>`;
  li.children[1].textContent = eventKind(e);
  li.children[2].textContent = eventLabel(e);
  list.prepend(li);
  while (list.children.length > 80) list.lastChild.remove();
}

export function showState(state) {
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

export function showHealth(h) {
  if (!h || !h.period_error_ms) return;
  $("#loop").textContent = `${fmt(h.rate_hz, 0)} Hz · p99 ${fmt(h.period_error_ms.p99, 2)} ms · ${h.overruns} overruns`;
}

export function showDriver(d) {
  if (!d || !d.name) return;
  const parts = [d.name, d.address, d.link];
  if (d.rtt_p99_ms !== undefined && d.rtt_p99_ms !== null) parts.push(`rtt p99 ${fmt(d.rtt_p99_ms, 2)} ms`);
  if (d.stale_reads !== undefined) parts.push(`${d.stale_reads} stale`);
  const el = $("#driver");
  el.textContent = parts.filter((p) => p !== undefined && p !== null).join(" · ");
  el.classList.toggle("bad", d.link !== undefined && d.link !== "up");
}

export function showRunClock(s) {
  const run = pamlab.run;
  const el = $("#run-clock");
  if (!run || run.endT !== null || s.run_id !== run.id) { el.textContent = ""; return; }
  const since = s.t - run.startT;
  el.textContent = `run ${run.id} · ${fmt(since, 1)} s` + (run.liftS !== null ? ` · lift ${since >= run.liftS ? "+" : ""}${fmt(since - run.liftS, 1)} s` : "");
}
