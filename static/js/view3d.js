// The 3D view (viser), framed, paused where WebGL would be drawn on the CPU.
import { api } from "./api.js";
import { pamlab } from "./state.js";
import { $ } from "./util.js";

// ---------------------------------------------------------------- the 3D view
// the 3D view is served by the web process at /view3d/, signed in by a cookie this call sets
export async function view3dUrl(status) {
  if (!status.viser_port) return null;
  const view = await api("/api/view3d/session", { method: "POST" });
  return view.path;
}

// A browser that draws WebGL on the CPU (no GPU, or a software rasteriser) spends a core or more on the 3D
// view's frames, beside the control loop on the rig PC (headless Chromium: about 0.9 core, measured). There it
// starts paused and says why; the operator's own choice, either way, is remembered.
export const VIEW3D_KEY = "pamlab.view3d";
export function webglInSoftware() {
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    if (!gl) return true;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const renderer = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return /swiftshader|llvmpipe|softpipe|software/i.test(renderer);
  } catch {
    return true;
  }
}
export const view3d = { software: null, loaded: false };
export function view3dWanted() {
  const chosen = localStorage.getItem(VIEW3D_KEY);
  if (chosen === "on" || chosen === "off") return chosen === "on";
  if (view3d.software === null) view3d.software = webglInSoftware();
  return !view3d.software;
}
export async function showView3d(status) {
  const frame = $("#view3d");
  const wanted = view3dWanted();
  $("#view3d-toggle").textContent = wanted ? "Hide" : "Show";
  const note3d = $("#view3d-note");
  note3d.hidden = wanted;
  note3d.textContent = !status.viser_port ? "The 3D view is off in this service (PAMLAB_VISER_PORT=0)."
    : view3d.software && localStorage.getItem(VIEW3D_KEY) === null
      ? "Paused: this browser draws 3D without a GPU, which would take about a core from the rig PC. Show starts it."
      : "Hidden. Show starts it again.";
  frame.hidden = !wanted;
  if (wanted && !view3d.loaded) {
    const url = await view3dUrl(status);
    if (url) { frame.src = url; view3d.loaded = true; }
  } else if (!wanted && view3d.loaded) {
    frame.removeAttribute("src");
    view3d.loaded = false;
  }
}
$("#view3d-toggle").addEventListener("click", () => {
  localStorage.setItem(VIEW3D_KEY, view3dWanted() ? "off" : "on");
  if (pamlab.status) showView3d(pamlab.status);
});
