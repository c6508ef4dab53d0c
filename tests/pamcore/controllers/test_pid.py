import math

import pytest

from pamcore.controllers import Measurement, Reference, make_controller
from pamcore.controllers.gains import PIDGains
from pamcore.params import ParameterError

DT = 1e-3


def run(controller, reference, measurement, ticks):
    command = None
    for i in range(ticks):
        command = controller.update(i * DT, DT, reference, measurement)
    return command


def test_proportional_output_settles_to_kp_times_error():
    c = make_controller("pid", {"k_p": 2.0, "k_i": 0.0})
    cmd = run(c, Reference(0.6), Measurement(0.5, 2e5), 3000)
    assert cmd.u == pytest.approx(0.2, rel=1e-6)
    assert cmd.p_term == pytest.approx(0.2)


def test_output_low_pass_reaches_63_percent_after_one_time_constant():
    c = make_controller("pid", {"k_p": 2.0, "k_i": 0.0, "output_cutoff_hz": 5.0})
    tau_ticks = round(1.0 / (2 * math.pi * 5.0) / DT)
    cmd = run(c, Reference(0.6), Measurement(0.5, 2e5), tau_ticks)
    assert cmd.u / 0.2 == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_integral_term_is_ki_times_the_error_integral():
    c = make_controller("pid", {"k_p": 0.0, "k_i": 2.5})
    cmd = run(c, Reference(0.6), Measurement(0.5, 2e5), 1000)
    assert cmd.i_term == pytest.approx(2.5 * 0.1 * 1.0, rel=1e-9)


def test_integral_bound_clamps_the_term_itself():
    c = make_controller("pid", {"k_p": 0.0, "k_i": 2.5, "integral_limit_v": 0.3})
    cmd = run(c, Reference(0.8), Measurement(0.5, 2e5), 5000)
    assert cmd.i_term == pytest.approx(0.3)


def test_derivative_on_measurement_ignores_reference_ramps():
    on_error = make_controller("pid", {"k_p": 0.0, "k_i": 0.0, "k_d": 1.0, "output_cutoff_hz": 500.0})
    on_meas = make_controller(
        "pid",
        {"k_p": 0.0, "k_i": 0.0, "k_d": 1.0, "derivative_on_measurement": 1.0, "output_cutoff_hz": 500.0},
    )
    for i in range(2000):
        ref = Reference(0.2 + 0.25 * i * DT, 0.25)
        a = on_error.update(i * DT, DT, ref, Measurement(0.2, 2e5))
        b = on_meas.update(i * DT, DT, ref, Measurement(0.2, 2e5))
    assert a.d_term == pytest.approx(0.25, rel=1e-3)
    assert b.d_term == pytest.approx(0.0, abs=1e-12)


def test_align_makes_a_switch_bumpless():
    c = make_controller("pid")
    ref, meas = Reference(0.9), Measurement(0.85, 3e5)
    c.align(0.42, ref, meas)
    cmd = c.update(0.0, DT, ref, meas)
    assert cmd.u == pytest.approx(0.42, abs=2e-3)


def test_live_kp_change_does_not_jump_the_output():
    c = make_controller("pid")
    ref, meas = Reference(0.9), Measurement(0.8, 3e5)
    before = run(c, ref, meas, 2000)
    c.set_gains(PIDGains(k_p=5.0, k_i=2.5))
    after = c.update(2.0, DT, ref, meas)
    assert abs(after.u - before.u) < 2e-3
    assert after.p_term == pytest.approx(0.5)


@pytest.mark.parametrize(
    "gains",
    [
        {"k_p": math.nan},
        {"k_p": -1.0},
        {"k_i": math.inf},
        {"k_d": 11.0},
        {"integral_limit_v": -0.1},
        {"derivative_on_measurement": 0.5},
    ],
)
def test_bad_gains_are_refused(gains):
    with pytest.raises(ParameterError):
        make_controller("pid", gains)


def test_unknown_gain_is_refused():
    with pytest.raises(ParameterError, match="not a gain"):
        make_controller("pid", {"g1": 0.4})
