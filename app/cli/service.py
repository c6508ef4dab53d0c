"""`pamlab serve` and `pamlab rig-emulator`: the commands that run a service."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from app.cli.args import UsageError, finite, payload_change, plant_overrides, validation_text
from app.cli.users import user_service
from app.schemas.motion import PAYLOAD_MAX_KG


def cmd_serve(args: argparse.Namespace) -> None:
    from app.server import exposure_problems, is_loopback, serve
    from app.settings import Settings

    overrides = {
        k: v
        for k, v in {
            "host": args.host,
            "port": args.port,
            "database_url": args.database_url,
            "viser_port": args.viser_port,
            "driver": args.driver,
        }.items()
        if v is not None
    }
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        raise UsageError(validation_text(exc)) from None
    try:
        settings.rate_hz()  # an unknown driver, or a rate above the driver's maximum (its capabilities)
    except ValueError as exc:
        raise UsageError(f"control_rate_hz: {exc}") from None
    if not is_loopback(settings.host):
        problems = exposure_problems(settings, users_exist=user_service(settings.database_url).count() > 0)
        if problems:
            raise UsageError("; ".join(problems))
    serve(settings)


def cmd_rig_emulator(args: argparse.Namespace) -> None:
    from app.rig.device import PayloadStep
    from app.rig.emulator import PLANTS, EmulatorConfig, ListenError, derive_http_port, run_emulator

    checks = [
        ("--port", 0 <= args.port <= 65535, f"{args.port} is not a TCP port (0: any free one)"),
        ("--http-port", args.http_port is None or 0 <= args.http_port <= 65535, f"{args.http_port} is not a TCP port"),
        ("--unit", 1 <= args.unit <= 247, f"{args.unit} is not a Modbus unit id 1-247"),
        ("--plant", args.plant in PLANTS, f"{args.plant!r} is not available here; this build has {sorted(PLANTS)}"),
        ("--payload-kg", 0 <= args.payload_kg <= PAYLOAD_MAX_KG, f"{args.payload_kg} is outside 0-{PAYLOAD_MAX_KG} kg"),
        ("--rate-hz", 100 <= args.rate_hz <= 10_000, f"{args.rate_hz} is outside 100-10000 Hz"),
        ("--watchdog-ms", 1 <= args.watchdog_ms <= 10_000, f"{args.watchdog_ms} is outside 1-10000 ms"),
        ("--latency-ms", args.latency_ms >= 0, "must not be negative"),
        ("--jitter-ms", args.jitter_ms >= 0, "must not be negative"),
        ("--drop-probability", 0 <= args.drop_probability <= 1, "must be 0-1"),
    ]
    for flag, ok, why in checks:
        if not ok:
            raise UsageError(f"{flag}: {why}")
    overrides = plant_overrides(args.plant, args.plant_file)
    try:
        http_port = derive_http_port(args.port, args.http_port)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    config = EmulatorConfig(
        host=args.host,
        port=args.port,
        http_port=None if args.no_http else http_port,
        unit=args.unit,
        plant=args.plant,
        plant_overrides=overrides,
        payload_kg=args.payload_kg,
        payload_changes=[PayloadStep(c.time_s, c.payload_kg, c.ramp_s) for c in args.payload_change or []],
        rest_angle_deg=args.rest_angle_deg,
        rate_hz=args.rate_hz,
        watchdog_ms=args.watchdog_ms,
        seed=args.seed,
        latency_ms=args.latency_ms,
        jitter_ms=args.jitter_ms,
        drop_probability=args.drop_probability,
    )
    if args.write_payload_holds:
        _write_payload_holds(config, Path(args.write_payload_holds))
        return
    try:
        run_emulator(config)
    except ListenError as exc:
        raise UsageError(str(exc)) from None


def _write_payload_holds(config: Any, path: Path) -> None:
    """The holds a Modbus rig's payload estimate is calibrated on, measured on this emulated rig's plant at
    the Modbus control rate, as weights hung on a real one give them; then exit (no device is served)."""
    from app.control.drivers.modbus import DEFAULT_RATE_HZ
    from app.rig.emulator import PLANTS
    from app.rig.payload_holds import emulator_holds, write_holds
    from pamcore.plant_file import plant_with_overrides

    plant = plant_with_overrides(PLANTS[config.plant](), config.plant_overrides)
    try:
        write_holds(path, emulator_holds(plant, DEFAULT_RATE_HZ, seed=config.seed))
    except OSError as exc:
        raise UsageError(f"--write-payload-holds: {exc}") from None
    print(f"pamlab: wrote the payload holds of plant {config.plant!r} to {path}", file=sys.stderr)


def add_parsers(sub: Any) -> None:
    sv = sub.add_parser("serve", help="the service: web process, control process, database")
    sv.add_argument("--host")
    sv.add_argument("--port", type=int)
    sv.add_argument("--database-url", help="any SQLAlchemy URL (default sqlite:///pamlab.db)")
    sv.add_argument("--viser-port", type=int)
    sv.add_argument("--driver", choices=("sim", "modbus"))
    sv.set_defaults(handler=cmd_serve)

    em = sub.add_parser("rig-emulator", help="the emulated rig as a Modbus TCP device (docs/modbus.md)")
    em.add_argument("--host", default="127.0.0.1", help="Modbus listen address")
    em.add_argument("--port", type=int, default=5020, help="Modbus TCP port (0: any free one, printed)")
    em.add_argument("--http-port", type=int, help="loopback HTTP endpoint for payload and faults (--port + 1)")
    em.add_argument("--no-http", action="store_true")
    em.add_argument("--unit", type=int, default=1, help="Modbus unit id the device answers to")
    em.add_argument("--plant", default="paper-sim", help="pamcore plant preset")
    em.add_argument("--plant-file", help="JSON object of PlantParams overrides on --plant (docs/identification.md)")
    em.add_argument("--payload-kg", type=finite, default=0.0)
    em.add_argument("--payload-change", type=payload_change, action="append", metavar="T:M:RAMP_S")
    em.add_argument("--rest-angle-deg", type=finite, default=10.0, help="where the arm rests at power-up")
    em.add_argument("--rate-hz", type=finite, default=2000.0, help="device sample and plant step rate")
    em.add_argument("--watchdog-ms", type=finite, default=50.0)
    em.add_argument("--seed", type=int, default=0, help="sensor-noise and link-fault seed")
    em.add_argument("--latency-ms", type=finite, default=0.0, help="added to every reply")
    em.add_argument("--jitter-ms", type=finite, default=0.0, help="uniform extra latency 0..J")
    em.add_argument("--drop-probability", type=finite, default=0.0, help="fraction of replies never sent")
    em.add_argument(
        "--write-payload-holds",
        metavar="FILE",
        help="write the holds a Modbus rig's payload estimate is calibrated on (PAMLAB_MODBUS_PAYLOAD_HOLDS_FILE), "
        "measured on this plant, and exit",
    )
    em.set_defaults(handler=cmd_rig_emulator)
