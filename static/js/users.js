// The admin's users screen: the users, add one, change a role, set a password, remove one; under the API's
// rules (app/services/users.py): the last admin is neither removed nor demoted, and no admin removes or
// demotes themself. The screen says so on the controls it disables; the server refuses the rest (409).
import { api, note } from "./api.js";
import { pamlab } from "./state.js";
import { $, esc } from "./util.js";

const ROLES = ["viewer", "operator", "admin"];
const SELF = "you may not demote or remove yourself: another admin may";
const LAST_ADMIN = "the last admin is neither demoted nor removed: make another admin first";

export async function loadUsers() {
  if (pamlab.user?.role !== "admin") return;
  try {
    render(await api("/api/users"));
    $("#users-error").textContent = "";
  } catch (err) {
    $("#users-error").textContent = err.message;
  }
}

function render(users) {
  const admins = users.filter((u) => u.role === "admin").length;
  const me = pamlab.user.username;
  const rows = users.map((u) => {
    const name = esc(u.username);
    const locked = u.username === me ? SELF : u.role === "admin" && admins <= 1 ? LAST_ADMIN : "";
    const options = ROLES.map((r) => `<option${r === u.role ? " selected" : ""}>${r}</option>`).join("");
    const lock = locked ? ` disabled title="${esc(locked)}"` : "";
    return `<tr data-user="${name}" data-testid="user-row-${name}"><td class="text">${name}</td>` +
      `<td class="text"><select data-act="role" data-testid="user-role-${name}"${lock}>${options}</select></td>` +
      `<td class="text">${esc(String(u.created_at).replace("T", " ").slice(0, 16))}</td>` +
      `<td class="text actions"><input type="password" autocomplete="new-password" placeholder="new password" data-testid="user-password-${name}">` +
      ` <button data-act="password" data-testid="user-set-password-${name}">Set password</button></td>` +
      `<td class="text actions"><button data-act="remove" data-testid="user-remove-${name}"${lock}>Remove</button></td></tr>`;
  });
  $("#user-list").innerHTML = `<tr><th class="text">user</th><th class="text">role</th><th class="text">added</th>` +
    `<th class="text">password</th><th class="text"></th></tr>${rows.join("")}`;
}

async function change(path, options, done) {
  let refused = "";
  try {
    await api(path, options);
    note(done, "ok");
  } catch (err) {
    refused = err.message;
  }
  await loadUsers(); // clears the error line when the list loads: the refusal is said after it, or it flashes
  if (refused) $("#users-error").textContent = refused;
}

$("#user-list").addEventListener("change", (ev) => {
  const select = ev.target.closest("select[data-act=role]");
  if (!select) return;
  const name = select.closest("tr").dataset.user;
  change(`/api/users/${encodeURIComponent(name)}`, { method: "PATCH", body: { role: select.value } },
    `${name} is now ${select.value}`);
});

$("#user-list").addEventListener("click", (ev) => {
  const button = ev.target.closest("button[data-act]");
  if (!button) return;
  const row = button.closest("tr");
  const name = row.dataset.user;
  const path = `/api/users/${encodeURIComponent(name)}`;
  if (button.dataset.act === "password") {
    const field = row.querySelector("input[type=password]");
    if (!field.value) { $("#users-error").textContent = `${name}: type the new password first`; return; }
    change(path, { method: "PATCH", body: { password: field.value } }, `password of ${name} set`);
  } else if (button.dataset.act === "remove") {
    // two steps: the first click asks, the second removes
    if (button.dataset.armed !== "1") {
      button.dataset.armed = "1";
      button.textContent = `Remove ${name}?`;
      setTimeout(() => { button.dataset.armed = ""; button.textContent = "Remove"; }, 5000);
      return;
    }
    change(path, { method: "DELETE" }, `${name} removed`);
  }
});

$("#user-add").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target);
  const body = { username: String(f.get("username")).trim(), password: String(f.get("password")), role: f.get("role") };
  change("/api/users", { method: "POST", body }, `${body.username} added as ${body.role}`).then(() => {
    if (!$("#users-error").textContent) ev.target.reset();
  });
});
