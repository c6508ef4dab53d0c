// STOP: the button and the keyboard.
import { api, note } from "./api.js";
import { clearFieldError } from "./gains.js";
import { pamlab } from "./state.js";
import { $ } from "./util.js";

// ---------------------------------------------------------------- STOP, always
export async function estop() {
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

export const NOT_FIELDS = ["button", "checkbox", "radio", "submit", "reset", "image", "file", "color"];
export function isField(el) {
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

export function cancelEdit(el) {
  if (el.dataset.before !== undefined) el.value = el.dataset.before;
  const row = el.closest(".gain");
  if (row) clearFieldError(row);
  el.blur();
}
