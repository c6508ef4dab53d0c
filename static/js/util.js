// Small helpers: DOM lookup, number and text formatting, the metrics' names and units.

export const $ = (sel, root = document) => root.querySelector(sel);
export const $$ = (sel, root = document) => [...root.querySelectorAll(sel)];
export const fmt = (v, d = 1) => (v === null || v === undefined || Number.isNaN(v) ? "—" : Number(v).toFixed(d));
export const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
export const clock = (wallS) => new Date(wallS * 1000).toLocaleTimeString([], { hour12: false });

// the same names and units everywhere: tables, plots, the overlay
export const METRICS = {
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
export const metricHead = (key) => {
  const m = METRICS[key];
  return `<th class="num" title="${esc(m.title || "")}" data-sort="${key}">${m.label}${m.unit ? ` [${m.unit}]` : ""}</th>`;
};
export const gainText = (v) => (v === null || v === undefined ? "off" : String(Number(Number(v).toPrecision(6))));

export function debounce(fn, ms) {
  let t;
  return (...a) => { clearTimeout(t); t = setTimeout(() => fn(...a), ms); };
}
