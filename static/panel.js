// pamlab operator panel: sign-in, always-visible state and STOP, run control, live gains, live plots,
// the 3D view, and run history. Talks only to the pamlab API; every number shown comes from it.
"use strict";

const pamlab = (window.pamlab = {
  token: sessionStorage.getItem("pamlab-token"),
  user: JSON.parse(sessionStorage.getItem("pamlab-user") || "null"),
  ws: null,
  connected: false,
  reconnects: 0,
  samplesSeen: 0,
  controllers: {},
  status: null,
  pending: {},
  paused: false,
});

const WINDOW_S = 30;
const $ = (sel, root = document) => root.querySelector(sel);
const $$ = (sel, root = document) => [...root.querySelectorAll(sel)];
const fmt = (v, d = 1) => (v === null || v === undefined || Number.isNaN(v) ? "—" : Number(v).toFixed(d));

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
  if (res.status === 401 && !form) signOut();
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
  if (data && data.detail) return `${status}: ${data.detail}`;
  return `HTTP ${status}`;
}

// ---------------------------------------------------------------- sign-in and roles
function signOut() {
  pamlab.token = null;
  sessionStorage.removeItem("pamlab-token");
  showSignIn();
}

function showSignIn() {
  $("#signin").hidden = false;
  $("#tabs").hidden = true;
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

function applyRole() {
  const role = pamlab.user?.role || "viewer";
  $("#who").textContent = `${pamlab.user?.username} (${role})`;
  const canOperate = role === "operator" || role === "admin";
  $$("[data-needs=operator]").forEach((el) => {
    el.disabled = !canOperate;
    el.title = canOperate ? el.title.replace(/^viewer accounts.*$/, "") : "viewer accounts may watch and press STOP only";
  });
  $$("#gains input").forEach((el) => { el.disabled = !canOperate; });
}

// ---------------------------------------------------------------- STOP, always
async function estop() {
  try {
    await api("/api/estop", { method: "POST" });
  } catch (err) {
    $("#reason").textContent = `STOP failed: ${err.message}`;
  }
}
$("#stop").addEventListener("click", estop);
document.addEventListener("keydown", (ev) => {
  const typing = ["INPUT", "SELECT", "TEXTAREA"].includes(document.activeElement?.tagName);
  if (ev.key === "Escape" || (ev.key === " " && !typing)) {
    ev.preventDefault();
    estop();
  }
});

// ---------------------------------------------------------------- live telemetry
function connect() {
  if (!pamlab.token) return;
  const proto = location.protocol === "https:" ? "wss" : "ws";
  // the token goes in the first message, never in the URL (URLs end up in access logs)
  const ws = new WebSocket(`${proto}://${location.host}/ws/telemetry?rate_hz=50`);
  pamlab.ws = ws;
  ws.onopen = () => { ws.send(JSON.stringify({ token: pamlab.token })); setLink(true); };
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = () => {
    setLink(false);
    if (pamlab.ws === ws && pamlab.token) {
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
  if (msg.type === "telemetry") {
    for (const s of msg.samples) addSample(s);
    const last = msg.samples[msg.samples.length - 1];
    showState(last.state);
    $("#angle").textContent = fmt(last.angle_deg, 1);
    $("#pressure").textContent = fmt(last.pressure_kpa, 0);
    $("#payload").textContent = fmt(last.payload_kg, 1);
  } else if (msg.type === "health") {
    showHealth(msg.loop);
  } else if (msg.type === "ack") {
    if (msg.applied && msg.applied.gains) showApplied(msg.applied.controller, msg.applied.gains, msg.seq);
  } else if (msg.type === "event" && msg.kind === "state") {
    $("#reason").textContent = msg.data.reason || "";
  }
}

function showState(state) {
  const el = $("#state");
  el.textContent = state;
  el.className = `state state-${state}`;
}

function showHealth(h) {
  if (!h || !h.period_error_ms) return;
  $("#loop").textContent = `${fmt(h.rate_hz, 0)} Hz · p99 ${fmt(h.period_error_ms.p99, 2)} ms · ${h.overruns} overruns`;
}

// ---------------------------------------------------------------- live plots (uPlot)
const live = { t: [], angle: [], angleD: [], p: [], pD: [], u: [], uff: [], ufb: [], err: [] };
const plots = {};

function plotOpts(title, series, height = 170) {
  return {
    title, width: 600, height,
    scales: { x: { time: false } },
    axes: [{ label: "t [s]" }, {}],
    series: [{ label: "t" }, ...series.map(([label, stroke, dash]) => ({ label, stroke, width: 1.5, dash }))],
    cursor: { drag: { x: true, y: false } },
  };
}

function makeLivePlots() {
  const mk = (id, title, series) => {
    const el = $(id);
    const p = new uPlot(plotOpts(title, series), [[], ...series.map(() => [])], el);
    new ResizeObserver(() => p.setSize({ width: el.clientWidth, height: 170 })).observe(el);
    return p;
  };
  plots.angle = mk("#plot-angle", "angle [deg]", [["desired", "#222", [6, 4]], ["measured", "#27c"]]);
  plots.pressure = mk("#plot-pressure", "pressure [kPa]", [["desired", "#222", [6, 4]], ["measured", "#c50"]]);
  plots.valve = mk("#plot-valve", "valve command [V]", [["u", "#111"], ["feedforward", "#2a7"], ["feedback", "#a2a"]]);
  plots.error = mk("#plot-error", "tracking error [deg]", [["θd − θ", "#d22"]]);
}

function addSample(s) {
  pamlab.samplesSeen += 1;
  const push = (k, v) => live[k].push(v === null ? null : v);
  push("t", s.t); push("angle", s.angle_deg); push("angleD", s.angle_desired_deg);
  push("p", s.pressure_kpa); push("pD", s.pressure_desired_kpa);
  push("u", s.u_v); push("uff", s.u_feedforward_v); push("ufb", s.u_feedback_v); push("err", s.error_deg);
  while (live.t.length && live.t[0] < s.t - WINDOW_S) for (const k in live) live[k].shift();
}

function redraw() {
  if (!pamlab.paused && plots.angle && live.t.length) {
    plots.angle.setData([live.t, live.angleD, live.angle]);
    plots.pressure.setData([live.t, live.pD, live.p]);
    plots.valve.setData([live.t, live.u, live.uff, live.ufb]);
    plots.error.setData([live.t, live.err]);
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
  if (kind === "steps") return { kind, initial_angle_deg: num("initial_angle_deg"), steps: pairs("steps"), duration_s: num("duration_s") };
  if (kind === "waypoints") return { kind, points: pairs("points"), shape: f.get("shape"), hold_after_s: num("hold_after_s") };
  const spec = { kind, shape: f.get("shape") };
  for (const k of ["rest_angle_deg", "hold_angle_deg", "rest_s", "lift_s", "hold_s", "return_s", "final_rest_s"]) spec[k] = num(k);
  return spec;
}

let previewPlot = null;
async function updatePreview() {
  const form = $("#run-form");
  $$(".kind", form).forEach((el) => { el.hidden = !el.classList.contains(`kind-${form.kind.value}`); });
  try {
    const p = await api("/api/trajectory/preview", { method: "POST", body: { trajectory: trajectorySpec(form) } });
    const payload = Number(form.payload_kg.value);
    const title = `θd preview · ${p.duration_s} s · peak ${fmt(p.peak_rate_deg_s, 1)} °/s · ${payload} kg · ${form.controller.value}`;
    if (!previewPlot) {
      previewPlot = new uPlot(plotOpts(title, [["θd [deg]", "#27c"]], 120), [p.t_s, p.angle_deg], $("#preview"));
      new ResizeObserver(() => previewPlot.setSize({ width: $("#preview").clientWidth, height: 120 })).observe($("#preview"));
    } else {
      previewPlot.setData([p.t_s, p.angle_deg]);
      previewPlot.root.querySelector(".u-title").textContent = title;
    }
    $("#run-error").textContent = "";
  } catch (err) {
    $("#run-error").textContent = err.message;
  }
}
$("#run-form").addEventListener("input", debounce(updatePreview, 250));

$("#run-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const form = ev.target;
  const controller = form.controller.value;
  const body = { trajectory: trajectorySpec(form), payload_kg: Number(form.payload_kg.value), controller,
                 gains: controller === pamlab.status?.controller ? numericGains() : {} };
  try {
    const run = await api("/api/runs", { method: "POST", body });
    $("#run-error").textContent = `run ${run.id} started`;
  } catch (err) {
    $("#run-error").textContent = err.message;
  }
});

async function command(path, body) {
  try {
    await api(path, { method: "POST", body });
    $("#run-error").textContent = "";
  } catch (err) {
    $("#run-error").textContent = err.message;
  }
}
$("#run-stop").addEventListener("click", () => {
  const run = pamlab.status?.current_run;
  if (run) command(`/api/runs/${run}/stop`);
  else $("#run-error").textContent = "no run in progress";
});
$("#reset").addEventListener("click", () => command("/api/reset"));
$("#lower").addEventListener("click", () => command("/api/lower", { rate_deg_s: 5 }));
$("#sim-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target);
  command("/api/sim/payload", { payload_kg: Number(f.get("payload_kg")), ramp_s: Number(f.get("ramp_s")) });
});

// ---------------------------------------------------------------- live gains
function gainStep(info) {
  const span = (Number.isFinite(info.max) ? info.max : 5) - info.min;
  const raw = span / 200;
  const mag = 10 ** Math.floor(Math.log10(raw));
  return [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw);
}

function renderGains(name, applied) {
  const box = $("#gains");
  const schema = pamlab.controllers[name];
  $("#gains-controller").textContent = name;
  $("#switch-to").value = name;
  if (!schema) return;
  if (box.dataset.controller !== name) {
    box.dataset.controller = name;
    box.innerHTML = "";
    for (const [gain, info] of Object.entries(schema.gains)) {
      const step = gainStep(info);
      const max = Number.isFinite(info.max) ? info.max : 5;
      const row = document.createElement("div");
      row.className = "gain";
      row.dataset.gain = gain;
      row.innerHTML = `<span class="name" title="${info.doc}">${gain} <small>${info.unit}</small></span>
        <input type="range" min="${info.min}" max="${max}" step="${step}">
        <input type="number" min="${info.min}" max="${max}" step="${step}" data-testid="gain-${gain}">
        <button class="minus" data-needs="operator" title="−${step}">−</button>
        <button class="plus" data-needs="operator" title="+${step}">+</button>
        <span class="applied" data-testid="applied-${gain}"></span>`;
      const [range, number] = $$("input", row);
      const set = (v) => {
        const clamped = Math.min(max, Math.max(info.min, Number(v)));
        range.value = number.value = Number(clamped.toFixed(6));
        pamlab.pending[gain] = Number(number.value);
        markPending(row, gain);
      };
      range.addEventListener("input", () => set(range.value));
      number.addEventListener("change", () => set(number.value));
      $(".minus", row).addEventListener("click", () => set(Number(number.value) - step));
      $(".plus", row).addEventListener("click", () => set(Number(number.value) + step));
      box.appendChild(row);
    }
    pamlab.pending = {};
  }
  for (const row of $$(".gain", box)) {
    const gain = row.dataset.gain;
    const value = applied[gain];
    const [range, number] = $$("input", row);
    if (!(gain in pamlab.pending)) {
      range.value = number.value = value === null ? "" : value;
    }
    row.dataset.applied = value === null ? "off" : value;
    markPending(row, gain);
  }
  applyRole();
}

function markPending(row, gain) {
  const applied = row.dataset.applied;
  const pending = pamlab.pending[gain];
  const differs = pending !== undefined && String(pending) !== String(applied);
  row.classList.toggle("pending", differs);
  $(".applied", row).textContent = differs ? `pending ${pending} · applied ${applied}` : `applied ${applied}`;
}

function showApplied(controller, gains, seq) {
  for (const [k, v] of Object.entries(gains)) {
    if (pamlab.pending[k] !== undefined && Number(pamlab.pending[k]) === Number(v)) delete pamlab.pending[k];
  }
  pamlab.status = { ...(pamlab.status || {}), controller, gains };
  $("#gains-seq").textContent = `ack seq ${seq}`;
  renderGains(controller, gains);
}

function numericGains() {
  const out = {};
  for (const row of $$("#gains .gain")) {
    const v = $$("input", row)[1].value;
    out[row.dataset.gain] = v === "" ? null : Number(v);
  }
  return out;
}

$("#apply-gains").addEventListener("click", async () => {
  const changes = { ...pamlab.pending };
  if (!Object.keys(changes).length) { $("#gains-error").textContent = "nothing changed"; return; }
  try {
    const ack = await api("/api/controller/gains", { method: "PATCH", body: { gains: changes } });
    $("#gains-error").textContent = "";
    showApplied(ack.applied.controller, ack.applied.gains, ack.seq);
  } catch (err) {
    $("#gains-error").textContent = err.message;
  }
});

$("#switch").addEventListener("click", async () => {
  try {
    const ack = await api("/api/controller", { method: "PUT", body: { controller: $("#switch-to").value, gains: {} } });
    pamlab.pending = {};
    showApplied(ack.applied.controller, ack.applied.gains, ack.seq);
  } catch (err) {
    $("#gains-error").textContent = err.message;
  }
});

async function loadPresets() {
  const presets = await api("/api/presets");
  $("#presets").innerHTML = presets.map((p) => `<option value="${p.id}">${p.name} (${p.controller})</option>`).join("");
  pamlab.presets = presets;
}
$("#save-preset").addEventListener("click", async () => {
  const name = $("#preset-name").value.trim();
  try {
    await api("/api/presets", { method: "PUT", body: { name, controller: pamlab.status.controller, gains: numericGains() } });
    await loadPresets();
    $("#gains-error").textContent = `preset ${name} saved`;
  } catch (err) {
    $("#gains-error").textContent = err.message;
  }
});
$("#load-preset").addEventListener("click", async () => {
  const preset = (pamlab.presets || []).find((p) => String(p.id) === $("#presets").value);
  if (!preset) return;
  try {
    const ack = await api("/api/controller", { method: "PUT", body: { controller: preset.controller, gains: preset.gains } });
    pamlab.pending = {};
    showApplied(ack.applied.controller, ack.applied.gains, ack.seq);
  } catch (err) {
    $("#gains-error").textContent = err.message;
  }
});

// ---------------------------------------------------------------- status polling
async function pollStatus() {
  if (!pamlab.token) return;
  try {
    const s = await api("/api/status");
    pamlab.status = s;
    showState(s.state);
    $("#reason").textContent = s.reason || "";
    showHealth(s.loop_health);
    if (!pamlab.connected) {
      $("#angle").textContent = fmt(s.angle_deg, 1);
      $("#pressure").textContent = fmt(s.pressure_kpa, 0);
      $("#payload").textContent = fmt(s.payload_kg, 1);
    }
    renderGains(s.controller, s.gains);
    const frame = $("#view3d");
    if (s.viser_port && !frame.src) {
      // the 3D view is served by the web process at /view3d/, signed in by a cookie this call sets
      const view = await api("/api/view3d/session", { method: "POST" });
      frame.src = view.path;
    }
  } catch (err) {
    $("#reason").textContent = `status: ${err.message}`;
  }
}

// ---------------------------------------------------------------- history
let runsCache = [];
let sortKey = "id";
let sortDir = -1;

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
  $("#runs tbody").innerHTML = rows.map((r) => `<tr data-id="${r.id}">
    <td><input type="checkbox" class="pick" data-id="${r.id}"></td><td>${r.id}</td>
    <td>${(r.started_at || r.created_at || "").replace("T", " ").slice(0, 19)}</td><td>${r.controller}</td>
    <td>${fmt(r.payload_kg, 1)}</td><td>${r.status}</td><td>${fmt(metricOf(r, "nu"), 4)}</td>
    <td>${fmt(metricOf(r, "omega"), 3)}</td><td>${fmt(metricOf(r, "rms_error_deg"), 2)}</td>
    <td>${fmt(metricOf(r, "max_error_deg"), 2)}</td><td>${fmt(metricOf(r, "lag_s"), 2)}</td><td>${r.operator}</td></tr>`).join("");
}

$("#runs thead").addEventListener("click", (ev) => {
  const key = ev.target.dataset.sort;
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

const runPlots = {};
function eventMarkers(events) {
  // gain changes and other events drawn on the time axis, labelled with who and old -> new
  return {
    hooks: {
      draw: [(u) => {
        const ctx = u.ctx;
        ctx.save();
        for (const e of events) {
          if (e.t_s === null || e.t_s === undefined) continue;
          const x = u.valToPos(e.t_s, "x", true);
          ctx.strokeStyle = e.kind === "gain_change" ? "#c60" : "#888";
          ctx.setLineDash([4, 3]);
          ctx.beginPath(); ctx.moveTo(x, u.bbox.top); ctx.lineTo(x, u.bbox.top + u.bbox.height); ctx.stroke();
          ctx.fillStyle = ctx.strokeStyle;
          ctx.font = `${11 * devicePixelRatio}px sans-serif`;
          ctx.fillText(eventLabel(e), x + 4, u.bbox.top + 12 * devicePixelRatio);
        }
        ctx.restore();
      }],
    },
  };
}

function eventLabel(e) {
  if (e.kind === "gain_change") {
    return `${e.actor}: ` + Object.entries(e.data.changes).map(([k, c]) => `${k} ${c.old}→${c.new}`).join(", ");
  }
  if (e.kind === "state") return `${e.data.new} (${e.actor})`;
  if (e.kind === "run_ended") return `${e.data.status}: ${e.data.reason} (${e.actor})`;
  if (e.kind === "payload_change") return `payload ${e.data.old_kg}→${e.data.new_kg} kg over ${e.data.ramp_s} s (${e.actor})`;
  return `${e.kind} (${e.actor})`;
}

async function openRun(id) {
  const [run, tel] = await Promise.all([api(`/api/runs/${id}`), api(`/api/runs/${id}/telemetry?every=10`)]);
  $("#run-page").hidden = false;
  $("#overlay-page").hidden = true;
  $("#run-page").dataset.id = id;
  $("#run-title").textContent = `Run ${run.id} · ${run.controller} · ${run.payload_kg} kg · ${run.status}` +
    (run.status_reason ? ` (${run.status_reason})` : "") + ` · ${run.sample_count} samples`;
  const c = tel.columns;
  const markers = eventMarkers(run.events.filter((e) => ["gain_change", "controller_switched", "payload_change"].includes(e.kind)));
  const draw = (key, el, title, data, series) => {
    if (runPlots[key]) runPlots[key].destroy();
    const opts = plotOpts(title, series);
    opts.plugins = [markers];
    opts.width = $(el).clientWidth || 800;
    runPlots[key] = new uPlot(opts, data, $(el));
  };
  draw("angle", "#run-plot-angle", "angle [deg]", [c.t_s, c.angle_desired_deg, c.angle_deg], [["desired", "#222", [6, 4]], ["measured", "#27c"]]);
  draw("pressure", "#run-plot-pressure", "pressure [kPa]", [c.t_s, c.pressure_desired_kpa, c.pressure_kpa], [["desired", "#222", [6, 4]], ["measured", "#c50"]]);
  draw("valve", "#run-plot-valve", "valve [V]", [c.t_s, c.u_v, c.u_feedforward_v, c.u_feedback_v], [["u", "#111"], ["feedforward", "#2a7"], ["feedback", "#a2a"]]);
  const m = run.metrics || {};
  const keys = ["nu", "omega", "rms_error_deg", "max_error_deg", "lag_s", "overshoot_deg", "undershoot_deg", "settling_time_s", "steady_state_error_deg"];
  const phases = Object.entries(m.phases || {});
  $("#run-metrics").innerHTML = `<tr><th>phase</th>${keys.map((k) => `<th>${k}</th>`).join("")}</tr>` +
    [["whole run", m], ...phases].map(([name, s]) => `<tr><td>${name}</td>${keys.map((k) => `<td>${fmt(s[k], k === "nu" ? 5 : 2)}</td>`).join("")}</tr>`).join("");
  $("#run-events").innerHTML = run.events.map((e) => `<li>${fmt(e.t_s, 2)} s · ${e.kind} · ${eventLabel(e)}</li>`).join("");
}

$("#export-csv").addEventListener("click", async () => {
  const id = $("#run-page").dataset.id;
  const res = await fetch(`/api/runs/${id}/telemetry?format=csv`, { headers: { Authorization: `Bearer ${pamlab.token}` } });
  const url = URL.createObjectURL(await res.blob());
  const a = Object.assign(document.createElement("a"), { href: url, download: `run-${id}.csv` });
  a.click();
  URL.revokeObjectURL(url);
});

let overlayPlot = null;
$("#overlay").addEventListener("click", async () => {
  const ids = $$(".pick:checked").map((el) => el.dataset.id);
  if (ids.length < 2) { alert("pick two or more runs"); return; }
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
  const colours = ["#27c", "#c50", "#2a7", "#a2a", "#d22", "#777"];
  const data = [base, cmp.runs[0].angle_desired_deg, ...cmp.runs.map((r) => interp(base, r.t_s, r.angle_deg))];
  const series = [["desired (first run)", "#222", [6, 4]], ...cmp.runs.map((r, i) => [`#${r.id} ${r.controller} ${r.payload_kg} kg`, colours[i % colours.length]])];
  if (overlayPlot) overlayPlot.destroy();
  const opts = plotOpts("angle [deg] vs time from the start of the lift [s]", series, 260);
  opts.width = $("#overlay-plot").clientWidth || 800;
  overlayPlot = new uPlot(opts, data, $("#overlay-plot"));
  $("#overlay-table").innerHTML = `<tr><th>run</th><th>ν</th><th>ω</th><th>J (eq 18, weights ${cmp.weights.nu}/${cmp.weights.omega})</th></tr>` +
    cmp.runs.map((r) => `<tr><td>#${r.id} ${r.controller}</td><td>${fmt(r.nu, 5)}</td><td>${fmt(r.omega, 3)}</td><td>${fmt(r.j, 3)}</td></tr>`).join("");
});

// ---------------------------------------------------------------- tabs and start-up
$$("#tabs button").forEach((b) => b.addEventListener("click", () => {
  $$("#tabs button").forEach((x) => x.classList.toggle("active", x === b));
  $$(".view").forEach((v) => { if (v.id !== "signin") v.hidden = v.id !== b.dataset.view; });
  if (b.dataset.view === "history") loadRuns();
}));

function debounce(fn, ms) {
  let t;
  return (...a) => { clearTimeout(t); t = setTimeout(() => fn(...a), ms); };
}

let started = false;
async function start() {
  $("#signin").hidden = true;
  $("#tabs").hidden = false;
  $("#control").hidden = false;
  applyRole();
  try {
    const list = await api("/api/controllers");
    pamlab.controllers = Object.fromEntries(list.map((c) => [c.name, c]));
  } catch (err) {
    $("#reason").textContent = err.message;
    return;
  }
  if (!started) {
    started = true;
    makeLivePlots();
    requestAnimationFrame(redraw);
    setInterval(pollStatus, 1000);
  }
  await pollStatus();
  loadPresets();
  updatePreview();
  connect();
}

if (pamlab.token) start(); else showSignIn();
