// Sign-in, sign-out and what a role may press.
import { api, note } from "./api.js";
import { start } from "./main.js";
import { STATES_FOR, pamlab } from "./state.js";
import { $, $$ } from "./util.js";

// ---------------------------------------------------------------- sign-in and roles
export function signOut(why) {
  pamlab.token = null;
  sessionStorage.removeItem("pamlab-token");
  sessionStorage.removeItem("pamlab-user");
  const ws = pamlab.ws;
  pamlab.ws = null;
  if (ws) ws.close();
  showSignIn();
  if (why) note(why, "error");
}

export function showSignIn() {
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

export const canOperate = () => ["operator", "admin"].includes(pamlab.user?.role);
export const VIEWER_TITLE = "viewer accounts may watch and press STOP only";

export function applyRole() {
  const role = pamlab.user?.role || "viewer";
  const operate = canOperate();
  $("#who").textContent = pamlab.user ? `${pamlab.user.username} (${role})` : "";
  $("#readonly").hidden = !pamlab.user || operate;
  $("[data-testid=tab-users]").hidden = role !== "admin" || !pamlab.user;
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
