"""Modbus round trip and a loop-like fixed-rate exchange against `pamlab rig-emulator`, beside the
built-in simulator.

    python bench/bench_modbus.py [--seconds 60] [--rates 1000,500]

Starts the emulator as a separate process on a free localhost port, then for each rate runs a loop
shaped like the control process's: sleep to the tick's deadline, read with a deadline of half the
period, write the valve (centre), next tick. Prints per rate, measured in this one run: the read's
round trip p50/p99/max, the tick's period error p50/p99, stale reads, device faults, overruns (a tick
that started a whole period late), and the margin (period minus the p99 read), with the same loop on
the built-in simulator beside it. Nothing else should run meanwhile: on a shared machine the figures
are noisy.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.control.drivers import Driver, DriverConfig, DriverFault, StaleRead, make_driver
from app.rig.emulator_process import start_emulator

READ_SHARE = 0.5  # of the period, the read's deadline: the rest is the controller's and the sleep's


@dataclass
class Figures:
    driver: str
    rate_hz: float
    ticks: int
    read_ms: np.ndarray
    period_error_ms: np.ndarray
    stale: int
    faults: int
    overruns: int

    def row(self) -> str:
        period_ms = 1e3 / self.rate_hz
        p50, p99 = np.percentile(self.read_ms, [50, 99])
        e50, e99 = np.percentile(self.period_error_ms, [50, 99])
        return (
            f"{self.driver:<7}{self.rate_hz:>6.0f} {self.ticks:>8d} {p50:>8.3f} {p99:>8.3f} {self.read_ms.max():>8.2f}"
            f" {e50:>8.3f} {e99:>8.3f} {self.stale:>7d} {self.faults:>6d} {self.overruns:>8d}"
            f" {period_ms - p99:>9.3f}"
        )


HEADER = (
    f"{'driver':<7}{'Hz':>6} {'ticks':>8} {'read50':>8} {'read99':>8} {'readmax':>8}"
    f" {'err50':>8} {'err99':>8} {'stale':>7} {'fault':>6} {'overrun':>8} {'margin99':>9}"
)
UNITS = "(times in ms; read = one read() call = the Modbus round trip; margin99 = period - read99)"


def run_loop(driver: Driver, name: str, rate_hz: float, seconds: float) -> Figures:
    period = 1.0 / rate_hz
    n = round(seconds * rate_hz)
    read_s = np.zeros(n)
    error_s = np.zeros(n)
    stale = faults = overruns = 0
    deadline = time.monotonic()
    for k in range(n):
        now = time.monotonic()
        error_s[k] = now - deadline
        if error_s[k] > period:
            overruns += 1
            deadline = now
        began = time.perf_counter()
        try:
            driver.read(READ_SHARE * period)
        except StaleRead:
            stale += 1
        except DriverFault:
            faults += 1
            clear = getattr(driver, "clear_fault", None)
            if clear is not None:
                clear()
        read_s[k] = time.perf_counter() - began
        driver.write(driver.safe_output_v)
        deadline += period
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return Figures(name, rate_hz, n, read_s * 1e3, error_s * 1e3, stale, faults, overruns)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="per rate and driver")
    parser.add_argument("--rates", default="1000,500", help="comma-separated control rates [Hz]")
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    os.environ.setdefault("PAMLAB_RUNTIME_DIR", tempfile.mkdtemp(prefix="pamlab-bench-"))
    emulator = start_emulator("--no-http")
    results: list[Figures] = []
    try:
        for rate in rates:
            config = DriverConfig(dt=1.0 / rate, rest_angle_rad=np.radians(10.0), options={})
            sim = make_driver("sim", config)
            results.append(run_loop(sim, "sim", rate, args.seconds))
            modbus = make_driver(
                "modbus",
                DriverConfig(
                    dt=1.0 / rate,
                    rest_angle_rad=np.radians(10.0),
                    options={"port": emulator.port, "max_rate_hz": max(rate, 500.0)},
                ),
            )
            try:
                results.append(run_loop(modbus, "modbus", rate, args.seconds))
                info = modbus.info()
            finally:
                modbus.close()
            print(f"  modbus {rate:g} Hz: driver rtt p50 {info['rtt_p50_ms']:.3f} ms, p99 {info['rtt_p99_ms']:.3f} ms")
    finally:
        emulator.stop()
    print(f"\n{args.seconds:g} s per row, read deadline {READ_SHARE:.0%} of the period. {UNITS}")
    print(HEADER)
    for figures in results:
        print(figures.row())


if __name__ == "__main__":
    main()
