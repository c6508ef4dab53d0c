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

// inputs that take no typed text: Space operates them (a checkbox ticks), Esc has no edit to cancel
const NOT_TEXT = ["button", "checkbox", "radio", "submit", "reset", "image", "file", "color", "range"];
export function isTextEntry(el) {
  if (!el) return false;
  if (el.tagName === "INPUT") return !NOT_TEXT.includes(el.type);
  return el.tagName === "TEXTAREA" || el.isContentEditable;
}
// what Space operates by itself: there Space keeps its job and is not STOP
const SPACE_ROLES = ["button", "checkbox", "switch", "radio", "tab", "option", "menuitem", "link"];
export function spaceOperates(el) {
  if (!el || el === document.body || el === document.documentElement) return false;
  if (["BUTTON", "SELECT", "INPUT", "TEXTAREA", "SUMMARY"].includes(el.tagName) || el.isContentEditable) return true;
  if (el.tagName === "A" && el.hasAttribute("href")) return true;
  return SPACE_ROLES.includes(el.getAttribute("role"));
}
// Esc trips the e-stop from anywhere (a focused dropdown, button or checkbox too), except in a text field
// with an edit in progress: there it cancels the edit (back to the value it had on focus), and the next Esc
// stops. Space trips it where Space operates nothing else (the page, a table, a plot). Both are caught in
// the capture phase, before any control can keep the key to itself.
document.addEventListener("focusin", (ev) => { if (isTextEntry(ev.target)) ev.target.dataset.before = ev.target.value; });
window.addEventListener("keydown", (ev) => {
  const el = document.activeElement;
  if (ev.key === "Escape") {
    ev.preventDefault();
    if (isTextEntry(el) && el.dataset.before !== undefined && el.value !== el.dataset.before) cancelEdit(el);
    else estop();
  } else if (ev.key === " " && !spaceOperates(el)) {
    ev.preventDefault();
    estop();
  }
}, true);

export function cancelEdit(el) {
  if (el.dataset.before !== undefined) el.value = el.dataset.before;
  const row = el.closest(".gain");
  if (row) clearFieldError(row);
  el.blur();
}
