"""The report's "beyond the paper" section: the cascade controller (docs/model.md §9) against the paper's
five, and the targets issue 23 set for it, judged over the report's seeds.

These are pamlab's own targets, not the paper's claims: the rows are counted apart from the paper's.
Every controller runs at its default gains (one gain set for every payload) on the default lift-hold-return.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from app.report.claims._base import Claim, _claim, _fmt_list, grade, over_seeds
from app.report.study import DISTURBANCE_KG, RIG, SIM, disturbance
from pamcore.controllers import make_controller
from pamcore.metrics import CURVATURE_CUTOFF_HZ, score_batch
from pamcore.plant import plant_preset
from pamcore.sim import simulate_batch
from pamcore.trajectory import lift_hold_return

CONTROLLERS = ("pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy", "cascade")
PAYLOADS_KG = (0.0, 11.0, 23.0, 34.0, 45.0)
HOLD_WINDOW_S = 3.0
# issue 23's targets
RMS_45_DEG = 1.0
RMS_ALL_DEG = 1.3
HOLD_PTP_DEG = 0.5
DEFLECTION_DEG = 5.0
RECOVERY_BAND_DEG = 1.0
RECOVERY_S = 3.0


@dataclass(frozen=True)
class Row:
    """One controller on one plant at PAYLOADS_KG."""

    rms_error_deg: tuple[float, ...]
    omega: tuple[float, ...]
    hold_ptp_deg: tuple[float, ...]  # true angle, last HOLD_WINDOW_S of the hold: the sensor alone reads 0.15-deg steps


@dataclass(frozen=True)
class Step:
    """A 27-kg payload getting in during the hold (study.disturbance's schedule, on 0 kg)."""

    deflection_deg: float  # largest |error| of the measured angle while it is in
    recovered_after_s: float  # from the start of loading until |error| stays within RECOVERY_BAND_DEG


@dataclass
class Beyond:
    seed: int
    table: dict[tuple[str, str], Row]  # (plant, controller)
    steps: dict[tuple[str, str], Step]


def controller_table(plant_name: str, controller: str, seed: int) -> Row:
    trajectory = lift_hold_return()
    c = make_controller(controller)
    runs = simulate_batch(c, [c.gains], list(PAYLOADS_KG), trajectory, plant=plant_preset(plant_name), seed=seed)
    s = score_batch(runs.t, runs.theta_desired, runs.theta_measured, trajectory.phases, CURVATURE_CUTOFF_HZ)
    hold = trajectory.phase("hold")
    window = (runs.t >= hold.end_s - HOLD_WINDOW_S) & (runs.t < hold.end_s)
    ptp = np.degrees(np.ptp(runs.theta[:, window], axis=1))
    return Row(tuple(map(float, s.rms_error_deg)), tuple(map(float, s.omega)), tuple(map(float, ptp)))


def payload_step(plant: str, controller: str, seed: int) -> Step:
    d = disturbance(plant, controller, seed=seed)
    t = d.run.result.t
    error = np.abs(np.degrees(d.run.result.theta_desired - d.run.result.theta_measured))
    window = (t >= d.load_start_s) & (t < d.unload_start_s)
    outside = np.nonzero(window & (error > RECOVERY_BAND_DEG))[0]
    recovered = float(t[outside[-1]] - d.load_start_s) if outside.size else 0.0
    return Step(float(np.max(error[window])), recovered)


def study(seed: int, plants: tuple[str, ...] = (SIM, RIG)) -> Beyond:
    table = {(p, c): controller_table(p, c, seed) for p in plants for c in CONTROLLERS}
    steps = {(p, c): payload_step(p, c, seed) for p in plants for c in ("ff+fuzzy", "cascade")}
    return Beyond(seed, table, steps)


_TARGET = "issue 23 (pamlab's target, not the paper's)"


def targets(b: Beyond) -> list[Claim]:
    """The cascade's rows against issue 23's targets, one set per plant of the study."""
    rows = []
    for plant in dict.fromkeys(p for p, _ in b.table):
        cas, ff = b.table[plant, "cascade"], b.table[plant, "ff+fuzzy"]
        rms45, om45, ff_om45 = cas.rms_error_deg[-1], cas.omega[-1], ff.omega[-1]
        rows.append(
            _claim(
                f"beyond.{plant}.rms_45kg",
                "beyond",
                plant,
                _TARGET + ": the 45-kg lift-hold-return with RMS ≤ 1.0° and ω no higher than FF + fuzzy's",
                f"cascade at its default gains, 45 kg: yes if RMS ≤ {RMS_45_DEG:g}° and ω ≤ ff+fuzzy's; partly if one",
                f"RMS {rms45:.2f}°, ω {om45:.3f} (ff+fuzzy ω {ff_om45:.3f})",
                grade(rms45 <= RMS_45_DEG and om45 <= ff_om45, rms45 <= RMS_45_DEG or om45 <= ff_om45),
                "the cascade misses the 45-kg accuracy or smoothness target on this plant.",
            )
        )
        worst = max(cas.rms_error_deg)
        rows.append(
            _claim(
                f"beyond.{plant}.rms_every_payload",
                "beyond",
                plant,
                _TARGET + ": at 0, 11, 23, 34 and 45 kg with one gain set, RMS ≤ 1.3° everywhere",
                f"cascade, one gain set (its defaults): yes if RMS ≤ {RMS_ALL_DEG:g}° at every payload",
                "RMS " + _fmt_list(list(cas.rms_error_deg), "°") + " at " + ", ".join(f"{p:g}" for p in PAYLOADS_KG),
                grade(worst <= RMS_ALL_DEG),
                f"the worst payload's RMS is {worst:.2f}°.",
            )
        )
        worst_ptp = max(cas.hold_ptp_deg)
        rows.append(
            _claim(
                f"beyond.{plant}.hold_ptp",
                "beyond",
                plant,
                _TARGET + ": hold peak-to-peak ≤ 0.5° over the last 3 s of the hold at every payload",
                f"cascade, true angle, last {HOLD_WINDOW_S:g} s of the hold: yes if ≤ {HOLD_PTP_DEG:g}° at every "
                "payload",
                "peak-to-peak " + _fmt_list(list(cas.hold_ptp_deg), "°"),
                grade(worst_ptp <= HOLD_PTP_DEG),
                f"the hold swings {worst_ptp:.2f}° at its worst payload.",
            )
        )
        st = b.steps[plant, "cascade"]
        ok_d, ok_r = st.deflection_deg <= DEFLECTION_DEG, st.recovered_after_s <= RECOVERY_S
        rows.append(
            _claim(
                f"beyond.{plant}.payload_step",
                "beyond",
                plant,
                _TARGET + f": a {DISTURBANCE_KG:g}-kg payload getting in during the hold: deflection ≤ 5°, back "
                "within 1° in ≤ 3 s",
                f"cascade, 0 kg + {DISTURBANCE_KG:g} kg over 2 s during a 20-s hold: yes if the measured error stays "
                f"≤ {DEFLECTION_DEG:g}° and is within {RECOVERY_BAND_DEG:g}° for good ≤ {RECOVERY_S:g} s after loading "
                "starts; partly if one",
                f"deflection {st.deflection_deg:.2f}°, within {RECOVERY_BAND_DEG:g}° after "
                f"{st.recovered_after_s:.2f} s",
                grade(ok_d and ok_r, ok_d or ok_r),
                "the cascade's payload estimate does not take the new load up fast enough.",
            )
        )
    return rows


def evaluate(seeds: tuple[int, ...], plants: tuple[str, ...] = (SIM, RIG)) -> tuple[Beyond, list[Claim]]:
    """The section's tables at the first seed and its target rows over every seed."""
    studies = [study(s, plants) for s in seeds]
    return studies[0], over_seeds(tuple(seeds), [targets(b) for b in studies])


def section(b: Beyond, rows: list[Claim]) -> list[str]:
    """The report's markdown for the section."""
    n = Counter(c.verdict for c in rows)
    lines = [
        "## Beyond the paper: the cascade controller",
        "",
        "The cascade (docs/model.md §9) against the paper's five controllers, each at its default gains (one set "
        f"for every payload), lift-hold-return, seed {b.seed}. RMS and ω on the measured angle; hold peak-to-peak "
        f"on the true angle over the last {HOLD_WINDOW_S:g} s of the hold. These targets are pamlab's (issue 23), not "
        f"the paper's: **{len(rows)} target rows, counted apart from the paper's claims: {n['yes']} yes, "
        f"{n['partly']} partly, {n['no']} no.**",
        "",
    ]
    for plant in dict.fromkeys(p for p, _ in b.table):
        head = " | ".join(f"{p:g} kg" for p in PAYLOADS_KG)
        lines += [f"### {plant}", "", f"| controller | metric | {head} |", "|---|---|" + "---|" * len(PAYLOADS_KG)]
        for c in CONTROLLERS:
            r = b.table[plant, c]
            for label, values, fmt in (
                ("RMS [deg]", r.rms_error_deg, "{:.2f}"),
                ("ω", r.omega, "{:.3f}"),
                ("hold p-p [deg]", r.hold_ptp_deg, "{:.2f}"),
            ):
                lines.append(f"| {c} | {label} | " + " | ".join(fmt.format(v) for v in values) + " |")
        lines += ["", f"{DISTURBANCE_KG:g} kg getting in during the hold (0 kg before):", ""]
        lines += ["| controller | deflection [deg] | within 1° after [s] |", "|---|---|---|"]
        for (p, c), st in b.steps.items():
            if p == plant:
                lines.append(f"| {c} | {st.deflection_deg:.2f} | {st.recovered_after_s:.2f} |")
        lines.append("")
    lines += ["| target | plant | criterion | measured (first seed) | verdict | per seed | why not |", "|---" * 7 + "|"]
    for t in rows:
        spread = ", ".join(t.seed_verdicts) if t.seed_verdicts else "one seed"
        cells = (t.key, t.plant, t.criterion, t.measured, f"**{t.verdict}**", spread, t.why)
        lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    return [*lines, ""]


def as_json(b: Beyond, rows: list[Claim]) -> dict[str, object]:
    return {
        "payloads_kg": list(PAYLOADS_KG),
        "controllers": {
            plant: {c: vars(r) for (p, c), r in b.table.items() if p == plant}
            for plant in dict.fromkeys(p for p, _ in b.table)
        },
        "payload_step": {f"{c} on {p}": vars(st) for (p, c), st in b.steps.items()},
        "targets": [c.as_dict() for c in rows],
    }
