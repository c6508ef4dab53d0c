"""The 3D view (viser, its own port): upper link, forearm at the measured angle, the muscle bundle at its
current length and radius coloured by pressure, the tendon, the payload sized by its mass, and a
translucent ghost of the desired pose. Updated at 30 Hz from the latest telemetry sample."""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import math
import secrets
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.infra
from websockets.asyncio.server import ServerConnection

from app.control.shared.ring import INDEX
from pamcore import layout as ix
from pamcore.arm import joint_geometry
from pamcore.muscle import shape
from pamcore.plant import PlantParams, nominal_model

UPDATE_HZ = 30.0
SUPPLY_PA = 0.83e6
# what the view shows, x (out from the pivot) and z (up), in metres: the upper link's top at 0.7, the payload
# under the hanging forearm (0.5 m + the 45-kg sphere) at -0.62, the muscles' guide behind the pivot, the
# forearm's tip at 100 deg at 0.5; the camera frames it with FRAME_MARGIN around (tests/static: the arm's
# pixels span most of the frame's height at every panel size)
ENVELOPE_M = ((-0.06, 0.52), (-0.62, 0.72))
FRAME_MARGIN = 1.08
CAMERA_FOV_RAD = math.radians(40.0)
# New at every start of the web process, and known to it alone: its /view3d proxy (app/api/view3d.py)
# sends it with every request to viser, and a WebSocket to viser's port without it is closed before viser
# sends anything, so that the arm's state reaches nobody on the machine past the panel's sign-in.
PROXY_KEY = secrets.token_urlsafe(32)
PROXY_KEY_HEADER = "x-pamlab-view3d-key"
# viser's browser client, as the package ships it: the web process serves these files at /view3d/ to a
# signed-in browser (app/api/view3d.py), and viser's own port serves none
CLIENT_FILES = Path(viser.__file__).resolve().parent / "client" / "build"
_building = threading.Lock()


class _WebsocketOnly(viser.infra.WebsockServer):
    """viser's server without its HTTP file server: on its port a request that is not a WebSocket upgrade
    is refused by the WebSocket library (HTTP 400/426), whoever sends it; only the upgrade is served."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["http_server_root"] = None
        super().__init__(*args, **kwargs)


@contextlib.contextmanager
def _without_file_server() -> Iterator[None]:
    # viser builds its server as infra.WebsockServer(..., http_server_root=<its client>) inside its own
    # constructor and starts it there, with no option to leave the files out: swapped for the one call
    with _building:
        original = viser.infra.WebsockServer
        viser.infra.WebsockServer = _WebsocketOnly  # type: ignore[misc]
        try:
            yield
        finally:
            viser.infra.WebsockServer = original  # type: ignore[misc]


class ViewPortTaken(OSError):
    pass


def _carries_key(connection: ServerConnection) -> bool:
    offered = connection.request.headers.get(PROXY_KEY_HEADER, "") if connection.request is not None else ""
    return hmac.compare_digest(offered.encode(), PROXY_KEY.encode())


def _about_y(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


def pressure_colour(pressure_pa: float) -> tuple[int, int, int]:
    """Blue at atmosphere to red at supply."""
    f = min(max(pressure_pa / SUPPLY_PA, 0.0), 1.0)
    return (int(40 + 215 * f), int(90 + 40 * (1 - abs(2 * f - 1))), int(255 - 215 * f))


class ArmView:
    def __init__(
        self, host: str, port: int, latest: Callable[[], np.ndarray | None], params: PlantParams | None = None
    ) -> None:
        self.params = params or nominal_model()
        self.p = self.params.pack()
        self._latest = latest
        with _without_file_server():
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if self.server._websock_server._http_server_root is not None:
            self.server.stop()
            raise RuntimeError("viser serves its files on its own port: this viser is not one pamlab knows")
        self._admit_only_the_proxy()
        if port and self.server.get_port() != port:
            # viser moves to the next free port by itself: whatever holds this one would get the proxy's key
            self.server.stop()
            raise ViewPortTaken(f"the 3D view's port {port} is taken: set PAMLAB_VISER_PORT to a free one (or 0)")
        self.server.gui.configure_theme(show_logo=False, show_share_button=False)
        # viser's own panel (its "Connected" status, no controls of ours) as a rail at the right edge: docked,
        # it takes its strip from the canvas instead of floating over the arm
        self.server.gui.main_panel.dock_right()
        self.server.gui.main_panel.minimize()
        self._frame_the_arm()
        self._stop = threading.Event()
        self._build()
        self._thread = threading.Thread(target=self._run, name="pamlab-3d", daemon=True)
        self.updates = 0

    def _frame_the_arm(self) -> None:
        """The camera that fills the frame with what moves: from the upper link's top (0.7 m) down to the
        payload under the hanging forearm, and out to the forearm raised to 100 deg (ENVELOPE_M), seen from the
        side a little from above, with a narrow lens (less perspective stretch of the near parts)."""
        (x0, x1), (z0, z1) = ENVELOPE_M
        centre = np.array([(x0 + x1) / 2, 0.0, (z0 + z1) / 2])
        half = 0.5 * max(z1 - z0, x1 - x0) * FRAME_MARGIN
        distance = half / math.tan(CAMERA_FOV_RAD / 2)
        direction = np.array([0.22, -1.0, 0.12])
        self.server.initial_camera.fov = CAMERA_FOV_RAD
        self.server.initial_camera.look_at = tuple(centre)
        self.server.initial_camera.position = tuple(centre + distance * direction / np.linalg.norm(direction))

    def _build(self) -> None:
        scene = self.server.scene
        arm = self.params.arm
        self.link_length = arm.link_length_m
        scene.add_box("/upper_link", color=(150, 150, 160), dimensions=(0.05, 0.05, 0.7), position=(0.0, 0.0, 0.35))
        scene.add_icosphere("/pivot", radius=0.03, color=(60, 60, 60))
        self.forearm = scene.add_box("/forearm", color=(200, 200, 210), dimensions=(0.045, 0.045, self.link_length))
        self.ghost = scene.add_box(
            "/ghost", color=(80, 200, 120), dimensions=(0.045, 0.045, self.link_length), opacity=0.3
        )
        self.payload = scene.add_icosphere("/payload", radius=0.05, color=(230, 160, 40))
        count = int(self.p[ix.N_PAM])
        self.muscle_offsets = [(k - (count - 1) / 2) * 0.045 for k in range(count)]
        self.muscles = [
            scene.add_cylinder(f"/muscles/{k}", radius=1.0, height=1.0, color=(40, 90, 255)) for k in range(count)
        ]
        self.guide = (float(self.p[ix.GUIDE_E]), float(self.p[ix.GUIDE_H]))
        self.muscle_top = self.guide[1] + 0.08 + float(self.p[ix.L0])
        self.tendon = scene.add_line_segments(
            "/tendon", points=np.zeros((3, 2, 3)), colors=(30, 30, 30), thickness=0.006
        )

    def _admit_only_the_proxy(self) -> None:
        """Close every viser WebSocket that does not carry PROXY_KEY, in viser's own connect step (before its
        first message); the port serves no files (_WebsocketOnly)."""
        infra = self.server._websock_server
        live = infra._live_connections

        async def admit(client: viser.infra.WebsockClientConnection) -> None:
            connection = live.get(client.client_id)
            if connection is not None and not _carries_key(connection):
                await connection.close(1008, "the 3D view is served through pamlab's /view3d only")

        infra.on_client_connect(admit)
        loop = infra._background_event_loop
        for connection in tuple(live.values()):  # any that came in before the check was in place
            if loop is not None and not _carries_key(connection):
                asyncio.run_coroutine_threadsafe(connection.close(1008, "not through pamlab's /view3d"), loop)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self.server.stop()

    def _run(self) -> None:
        while not self._stop.wait(1.0 / UPDATE_HZ):
            row = self._latest()
            if row is not None:
                self.show(
                    float(row[INDEX["theta"]]),
                    float(row[INDEX["theta_d"]]),
                    float(row[INDEX["pressure"]]),
                    float(row[INDEX["payload_kg"]]),
                )

    def _forearm_pose(self, theta: float) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        half = 0.5 * self.link_length
        return (half * math.sin(theta), 0.0, -half * math.cos(theta)), _about_y(math.pi - theta)

    def show(self, theta: float, theta_d: float, pressure: float, payload_kg: float) -> None:
        if not math.isfinite(theta):
            return
        self.forearm.position, self.forearm.wxyz = self._forearm_pose(theta)
        self.ghost.visible = math.isfinite(theta_d)
        if math.isfinite(theta_d):
            self.ghost.position, self.ghost.wxyz = self._forearm_pose(theta_d)
        tip = (self.link_length * math.sin(theta), 0.0, -self.link_length * math.cos(theta))
        radius = 0.03 + 0.07 * (max(payload_kg, 0.0) / 45.0) ** (1 / 3)
        self.payload.visible = payload_kg > 0.1
        self.payload.position = (tip[0], 0.0, tip[2] - radius)
        self.payload.scale = radius / 0.05
        dl, _ = joint_geometry(theta, self.p)
        length, muscle_radius, _ = shape(dl, self.p)
        bottom = self.muscle_top - length
        colour = pressure_colour(pressure if math.isfinite(pressure) else 0.0)
        for handle, y in zip(self.muscles, self.muscle_offsets, strict=True):
            handle.position = (self.guide[0], y, bottom + length / 2)
            handle.scale = (muscle_radius, muscle_radius, length)
            handle.color = colour
        a, beta = float(self.p[ix.CRANK_A]), float(self.p[ix.CRANK_BETA])
        anchor = (a * math.sin(theta + beta), 0.0, -a * math.cos(theta + beta))
        guide = (self.guide[0], 0.0, self.guide[1])
        self.tendon.points = np.array(
            [
                [anchor, guide],
                [guide, (self.guide[0], 0.0, bottom)],
                [(self.guide[0], 0.0, bottom), (self.guide[0], 0.0, bottom)],
            ]
        )
        self.updates += 1
