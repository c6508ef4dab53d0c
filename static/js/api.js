// The pamlab API, and the panel's messages (success green, errors red, both clear).
import { signOut } from "./auth.js";
import { pamlab } from "./state.js";
import { $ } from "./util.js";

// ---------------------------------------------------------------- API
export async function api(path, { method = "GET", body, form } = {}) {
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
  if (res.status === 401 && !form) signOut("signed out: the session has expired; sign in again");
  const text = await res.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!res.ok) throw Object.assign(new Error(describeError(data, res.status)), { status: res.status, data });
  return data;
}

export function describeError(data, status) {
  if (data && Array.isArray(data.detail)) {
    return data.detail.map((e) => `${e.loc.filter((p) => p !== "body").join(".") || "request"}: ${e.msg}`).join("\n");
  }
  if (data && data.detail) return `${data.detail} (${status})`;
  return `HTTP ${status}`;
}

// ---------------------------------------------------------------- messages: success green, errors red, both clear
export function note(text, kind = "ok") {
  const box = $("#messages");
  const el = document.createElement("div");
  el.className = `message ${kind}`;
  el.setAttribute("data-testid", `message-${kind}`);
  el.innerHTML = `<span></span><button title="dismiss" aria-label="dismiss">×</button>`;
  el.firstChild.textContent = text;
  el.lastChild.addEventListener("click", () => el.remove());
  box.appendChild(el);
  while (box.children.length > 3) box.firstChild.remove();
  setTimeout(() => el.remove(), kind === "ok" ? 5000 : 15000);
}
