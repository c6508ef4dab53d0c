// Live gains: edit, apply with their ack, discard, switch controller, presets.
import { api, note } from "./api.js";
import { applyRole } from "./auth.js";
import { refreshRunGains } from "./runform.js";
import { pamlab } from "./state.js";
import { $, $$, esc, gainText } from "./util.js";

// ---------------------------------------------------------------- live gains
export function gainStep(info) {
  const range = (Number.isFinite(info.max) ? info.max : 5) - info.min;
  const raw = range / 200;
  const mag = 10 ** Math.floor(Math.log10(raw));
  return [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw);
}

export const round6 = (v) => Number(Number(v).toFixed(6));

export function renderGains(name, applied) {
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
export const isSwitch = (info) => info.min === 0 && info.max === 1 && info.unit === "-" && /^1:/.test(info.doc);

export function switchRow(gain, info) {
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

export function gainRow(gain, info) {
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

export function showValue(row, value) {
  if (row.classList.contains("switch")) { $("input", row).checked = Number(value) === 1; return; }
  const [range, number] = $$("input[type=range], input[type=number]", row);
  const toggle = $("input[type=checkbox]", row);
  if (toggle) toggle.checked = value !== null;
  row.classList.toggle("off", value === null);
  if (value !== null) range.value = number.value = value;
}

export function fieldError(row, gain, text) {
  pamlab.invalid.add(gain);
  $("input[type=number]", row).classList.add("invalid");
  $(".field-error", row).textContent = text;
}

export function clearFieldError(row) {
  pamlab.invalid.delete(row.dataset.gain);
  if (row.classList.contains("switch")) return;
  $("input[type=number]", row).classList.remove("invalid");
  $(".field-error", row).textContent = "";
}

export function markPending(row, gain) {
  const applied = row.dataset.applied;
  const pending = gain in pamlab.pending ? (pamlab.pending[gain] === null ? "off" : pamlab.pending[gain]) : undefined;
  const differs = pending !== undefined && String(pending) !== String(applied);
  if (pending !== undefined && !differs) delete pamlab.pending[gain];
  row.classList.toggle("pending", differs);
  $(".applied", row).textContent = differs ? `pending ${pending} · applied ${applied}` : `applied ${applied}`;
}

export function showApplied(controller, gains, seq) {
  for (const [k, v] of Object.entries(gains)) {
    if (k in pamlab.pending && String(pamlab.pending[k]) === String(v)) delete pamlab.pending[k];
  }
  pamlab.status = { ...(pamlab.status || {}), controller, gains };
  $("#gains-seq").textContent = `ack seq ${seq}`;
  renderGains(controller, gains);
}

export function discardPending() {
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

export async function loadPresets() {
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
