import math

import numpy as np
import pytest
import skfuzzy as fuzz
from skfuzzy import control as ctrl

from pamcore.controllers import Measurement, Reference, make_controller
from pamcore.controllers.kernel import (
    DEFUZZ_MAX_UNION,
    DEFUZZ_SUM_OF_AREAS,
    RULES,
    fuzzy_inference,
)

NAMES = ("NB", "NM", "NS", "ZO", "PS", "PM", "PB")
CENTRES = np.linspace(-1.0, 1.0, 7)
# docs/model.md §7: the output universe is the input one scaled by 2.5 (centres and widths)
SPAN = 2.5
OUT_CENTRES = SPAN * CENTRES
OUT_HALF_WIDTH = SPAN / 3


def test_rule_table_is_table_1_verbatim():
    # rows: error rate NB..PB; columns: error NB..PB (docs/model.md §3, item 6)
    printed = [
        "PB PB PM PS ZO ZO NS",
        "PB PM PM PS ZO NS NM",
        "PB PM PS ZO NS NM NB",
        "PB PM PS ZO NS NM NB",
        "PB PM PS ZO NS NM NB",
        "PM PS ZO NS NM NM NB",
        "PS ZO ZO NS NM NB NB",
    ]
    assert [[NAMES[v] for v in row] for row in RULES] == [row.split() for row in printed]


def test_rule_table_is_antisymmetric():
    for j in range(7):
        for i in range(7):
            assert RULES[6 - j, 6 - i] - 3 == -(RULES[j, i] - 3)


def _skfuzzy_system() -> ctrl.ControlSystemSimulation:
    universe_in = np.linspace(-1.0, 1.0, 601)
    universe_out = np.linspace(-SPAN * 4.0 / 3.0, SPAN * 4.0 / 3.0, 2001)
    e = ctrl.Antecedent(universe_in, "e")
    r = ctrl.Antecedent(universe_in, "r")
    out = ctrl.Consequent(universe_out, "u", defuzzify_method="centroid")
    for var, universe in ((e, universe_in), (r, universe_in)):
        for k, name in enumerate(NAMES):
            c = CENTRES[k]
            if k == 0:
                var[name] = fuzz.trimf(universe, [-1.0, -1.0, c + 1 / 3])
            elif k == 6:
                var[name] = fuzz.trimf(universe, [c - 1 / 3, 1.0, 1.0])
            else:
                var[name] = fuzz.trimf(universe, [c - 1 / 3, c, c + 1 / 3])
    for k, name in enumerate(NAMES):
        c = OUT_CENTRES[k]
        out[name] = fuzz.trimf(universe_out, [c - OUT_HALF_WIDTH, c, c + OUT_HALF_WIDTH])
    rules = [ctrl.Rule(e[NAMES[i]] & r[NAMES[j]], out[NAMES[RULES[j, i]]]) for j in range(7) for i in range(7)]
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))


def test_max_union_centroid_matches_scikit_fuzzy_mamdani():
    sim = _skfuzzy_system()
    grid = np.linspace(-0.97, 0.97, 15)
    worst = 0.0
    for x in grid:
        for y in grid:
            sim.input["e"] = x
            sim.input["r"] = y
            sim.compute()
            worst = max(worst, abs(sim.output["u"] - fuzzy_inference(x, y, DEFUZZ_MAX_UNION)))
    assert worst < 2.5e-3  # both integrate numerically; 2.5e-3 V is a thousandth of the span


def _brute_force_sum_of_areas(x: float, y: float) -> float:
    """Passino & Yurkovich COG: every fired rule contributes its own clipped output triangle."""
    universe = np.linspace(-SPAN * 4 / 3, SPAN * 4 / 3, 200_001)

    def mu(v: float, c: float, outer: int) -> float:
        if outer < 0 and v <= c:
            return 1.0
        if outer > 0 and v >= c:
            return 1.0
        return max(0.0, 1.0 - abs(v - c) * 3.0)

    num = den = 0.0
    for i in range(7):
        for j in range(7):
            w = min(mu(x, CENTRES[i], i - 3 if i in (0, 6) else 0), mu(y, CENTRES[j], j - 3 if j in (0, 6) else 0))
            if w <= 0:
                continue
            clipped = np.minimum(w, np.maximum(0.0, 1.0 - np.abs(universe - OUT_CENTRES[RULES[j, i]]) / OUT_HALF_WIDTH))
            num += np.trapezoid(clipped * universe, universe)
            den += np.trapezoid(clipped, universe)
    return num / den


@pytest.mark.parametrize(
    "x, y", [(0.1, 0.0), (0.37, -0.52), (-0.8, 0.25), (0.95, 0.95), (-0.2, 0.66), (0.5, -1.0), (0.0, 0.0)]
)
def test_sum_of_areas_cog_matches_numerical_integration(x, y):
    assert fuzzy_inference(x, y, DEFUZZ_SUM_OF_AREAS) == pytest.approx(_brute_force_sum_of_areas(x, y), abs=1e-6)


def test_inference_is_odd_and_saturates():
    for x, y in [(0.3, 0.1), (0.8, -0.4), (-0.15, 0.9)]:
        for method in (DEFUZZ_SUM_OF_AREAS, DEFUZZ_MAX_UNION):
            assert fuzzy_inference(-x, -y, method) == pytest.approx(-fuzzy_inference(x, y, method), abs=1e-9)
    assert fuzzy_inference(5.0, 0.0, DEFUZZ_SUM_OF_AREAS) == fuzzy_inference(1.0, 0.0, DEFUZZ_SUM_OF_AREAS)
    # a full positive error at zero rate fires NB alone: the output is the outer centre, -2.5
    assert fuzzy_inference(1.0, 0.0, DEFUZZ_SUM_OF_AREAS) == pytest.approx(-2.5)
    assert fuzzy_inference(-1.0, 0.0, DEFUZZ_MAX_UNION) == pytest.approx(2.5, abs=1e-3)


def test_positive_error_fills():
    controller = make_controller("fuzzy", {"output_cutoff_hz": 500.0})
    meas = Measurement(theta=math.radians(40), pressure_gauge=2e5)
    for _ in range(50):
        command = controller.update(0.0, 1e-3, Reference(math.radians(50)), meas)
    assert command.u > 0.1
    # e / g1 = 0.1745 / 0.45 -> COG of the table, times h, through the sign convention
    expected = -0.65 * fuzzy_inference(math.radians(10) / 0.45, 0.0, DEFUZZ_SUM_OF_AREAS)
    assert command.u == pytest.approx(expected, rel=1e-3)
    # by hand: e/g1 = 0.388 fires PS 0.836 and PM 0.164 at rate ZO -> NS (-2.5/3) and NM (-5/3), weighted by
    # the clipped areas w(2 - w): COG = -1.030, so u = 0.65 * 1.030 V (with +-1 it would be 0.268 V)
    assert command.u == pytest.approx(0.6694, abs=2e-3)
