// Plots (uPlot), read against the run: phases shaded, events marked.
import uPlot from "../node_modules/uplot/dist/uPlot.esm.js";
import { PLOT_HEIGHT, TOP_AXIS_PX } from "./state.js";

// ---------------------------------------------------------------- plots (uPlot), read against the run
// Overlay of a plot: the run's phases shaded behind the data, events as labelled lines over it, and a note
// when there is nothing to show. source() gives {phases: [{name, start, end}], marks: [{x, kind, label}], empty}.
export function runOverlay(source) {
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
export const span = (lo, hi) => (_u, min, max) => [Math.min(lo, min ?? lo), Math.max(hi, max ?? hi)];
export const symmetric = (least) => (_u, min, max) => { const m = Math.max(least, Math.abs(min ?? 0), Math.abs(max ?? 0)); return [-m, m]; };

// compact: a trace of the live grid. No title row, no legend and no x label of its own (the grid has one time
// axis label and one cursor readout, onCursor); its name inside the plot; its height is its box's (CSS).
export function makePlot(el, { title, yLabel, series, range, key, source, height = PLOT_HEIGHT, xLabel = "t [s]", topAxis, compact = false, onCursor }) {
  const axes = compact ? [{ size: 28 }, { label: yLabel, labelSize: 16, size: 50 }]
    : [{ label: xLabel, labelSize: 20 }, { label: yLabel, labelSize: 20, size: 54 }];
  const boxHeight = () => (compact ? Math.max(140, el.clientHeight) : height);
  if (compact) height = boxHeight();
  if (topAxis) {
    axes.push({ scale: "x", side: 0, label: topAxis.label, labelSize: 18, size: TOP_AXIS_PX, values: topAxis.values, grid: { show: false } });
    height += TOP_AXIS_PX;
  }
  const opts = {
    title: compact ? undefined : title,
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
    legend: { show: !compact, live: true },
    plugins: [runOverlay(source)],
    hooks: onCursor ? { setCursor: [(u) => onCursor(u)] } : {},
  };
  const plot = new uPlot(opts, [[], ...series.map(() => [])], el);
  if (compact) {
    const name = document.createElement("span");
    name.className = "plot-title";
    name.textContent = title;
    el.appendChild(name);
  }
  new ResizeObserver(() => {
    if (el.clientWidth) plot.setSize({ width: el.clientWidth, height: compact ? boxHeight() : height });
  }).observe(el);
  return plot;
}
