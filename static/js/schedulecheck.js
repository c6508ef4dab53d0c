// A saved gain schedule's check (app/services/schedules.py): the schedule's interpolated gains against the best
// fixed gain sets, 0-45 kg by 1 kg, and the knots a save with add_knots put where it lost. A check still
// running on the tuning cluster is asked for again until it has an answer.
import { api } from "./api.js";
import { esc } from "./util.js";

const q = (sel) => document.querySelector(sel);
const POLL_MS = 1000;
const POLL_FOR_MS = 180_000;

export function checkText(check) {
  if (!check) return "not checked (no tuning cluster in this service)";
  const added = check.added_knots_kg?.length ? ` Knots added at ${check.added_knots_kg.join(", ")} kg.` : "";
  const replaced = check.replaced_knots_kg?.length ? ` Knots replaced at ${check.replaced_knots_kg.join(", ")} kg.` : "";
  return `check: ${check.summary}.${added}${replaced}`;
}

// where the schedule loses: J scheduled against the best fixed set, at each losing payload
export function lossRows(check) {
  if (!check?.losses_kg?.length) return "";
  const at = (m) => check.payloads_kg.indexOf(m);
  return `<tr><th class="num">payload [kg]</th><th class="num">J scheduled</th><th class="num">J best fixed</th><th class="text">best fixed set</th></tr>` +
    check.losses_kg.map((m) => {
      const k = at(m);
      return `<tr data-testid="schedule-loss-${m}"><td class="num">${m}</td><td class="num">${Number(check.j_scheduled[k]).toFixed(4)}</td>` +
        `<td class="num">${Number(check.j_best_fixed[k]).toFixed(4)}</td><td class="text">${esc(check.best_fixed[k])}</td></tr>`;
    }).join("");
}

export function showCheck(check) {
  const out = q("#tune-schedule-check");
  out.hidden = false;
  q("#tune-schedule-check-text").textContent = checkText(check);
  q("#tune-schedule-check-text").className = check?.status === "checked" && !check.at_least_as_good ? "hint warn" : "hint";
  q("#tune-schedule-losses").innerHTML = lossRows(check);
}

export async function followCheck(saved) {
  showCheck(saved.check);
  const deadline = Date.now() + POLL_FOR_MS;
  let check = saved.check;
  while (check?.status === "pending" && Date.now() < deadline) {
    await new Promise((resolve) => setTimeout(resolve, POLL_MS));
    const versions = await api(`/api/tuning/schedules/${encodeURIComponent(saved.name)}`);
    check = versions.find((v) => v.version === saved.version)?.check ?? check;
    if (q("#tune-schedule-check").dataset.id !== String(saved.id)) return; // another save since
    showCheck(check);
  }
}
