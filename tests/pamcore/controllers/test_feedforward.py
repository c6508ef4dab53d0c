import math

import pytest

from pamcore import layout as ix
from pamcore.arm import joint_geometry
from pamcore.controllers import Measurement, Reference, make_controller
from pamcore.controllers.kernel import feedforward
from pamcore.muscle import muscle_state
from pamcore.statics import hold_pressure
from pamcore.valve import valve_flows


def test_desired_pressure_at_rest_is_the_holding_pressure(model):
    theta = math.radians(70)
    p_hold = hold_pressure(model, theta, 23.0)
    u, p_desired = feedforward(0.5, model.pack(), theta, 0.0, 0.0, p_hold, 23.0)
    assert p_desired == pytest.approx(p_hold, rel=1e-9)
    assert u == 0.0


def test_pressure_error_opens_the_valve_past_the_dead_band(model):
    theta = math.radians(70)
    p_hold = hold_pressure(model, theta, 23.0)
    u_low, _ = feedforward(0.5, model.pack(), theta, 0.0, 0.0, p_hold - 1e3, 23.0)
    u_high, _ = feedforward(0.5, model.pack(), theta, 0.0, 0.0, p_hold + 1e3, 23.0)
    assert u_low > 0.1
    assert u_high < -0.1


def test_commanded_flow_is_eq13_of_the_desired_pressure_rate(model):
    # Independent path: P_d from the statics, then mdot = (Pdot V + alpha P Vdot) / (R T alpha_in) by hand,
    # compared with the flow the commanded voltage actually passes (eq 1 through the table).
    p = model.pack()
    theta, omega, k_m, measured = math.radians(40), 0.2, 1.0, 150e3
    _, p_desired = feedforward(k_m, p, theta, omega, 0.0, measured, 11.0)
    dl, moment_arm = joint_geometry(theta, p)
    _, _, _, volume, dv_dl = muscle_state(dl, p)
    p_abs = measured + p[ix.P_ATM]
    mdot = (-k_m * (measured - p_desired) * volume + 1.2 * p_abs * (-dv_dl * moment_arm * omega)) / (
        287.05 * 293.15 * 1.4
    )
    u, _ = feedforward(k_m, p, theta, omega, 0.0, measured, 11.0)
    inflow, outflow = valve_flows(u, p_abs, p)
    assert mdot > 0
    assert inflow - outflow == pytest.approx(mdot, rel=1e-9)


def test_extension_branch_is_used_while_lowering(model):
    p = model.pack()
    theta = math.radians(60)
    _, rising = feedforward(0.5, p, theta, 0.1, 0.0, 2e5, 23.0)
    _, lowering = feedforward(0.5, p, theta, -0.1, 0.0, 2e5, 23.0)
    # the extension branch is stronger, so less pressure holds the same torque (friction aside)
    assert lowering < rising


def test_combined_controller_sums_feedforward_and_feedback():
    c = make_controller("ff+pid", {"output_cutoff_hz": 500.0})
    ref, meas = Reference(math.radians(50), 0.1), Measurement(math.radians(48), 2.2e5, 23.0)
    for i in range(200):
        cmd = c.update(i * 1e-3, 1e-3, ref, meas)
    assert cmd.u == pytest.approx(cmd.feedforward + cmd.feedback, abs=1e-12)
    assert cmd.feedback == pytest.approx(cmd.p_term + cmd.i_term, rel=1e-3)
    assert not math.isnan(cmd.pressure_desired_gauge)


def test_feedforward_alone_has_no_feedback_part():
    c = make_controller("ff")
    cmd = c.update(0.0, 1e-3, Reference(math.radians(50)), Measurement(math.radians(30), 2e5, 23.0))
    assert cmd.feedback == 0.0
    assert cmd.u == cmd.feedforward


@pytest.mark.parametrize("theta_deg, payload", [(15.0, 0.0), (20.0, 11.0), (70.0, 45.0)])
def test_feedforward_applies_the_whole_model_it_is_given(theta_deg, payload):
    # A non-nominal model (weaker muscle, large low-pressure deficit): the desired pressure at rest must be
    # the one at which that model's own forward torque (the plant equations, contraction branch) holds the
    # payload, not the nominal one's.
    from pamcore.arm import gravity_torque
    from pamcore.plant import joint_torque, nominal_model, rig_like_plant

    theta = math.radians(theta_deg)
    odd = rig_like_plant()
    packed = odd.pack()
    _, p_desired = feedforward(0.5, packed, theta, 0.0, 0.0, 1e5, payload)
    # omega = 1 rad/s puts the plant's hysteresis blend on the contraction branch (weight 1e-22)
    holding = gravity_torque(theta, payload, packed)
    assert joint_torque(theta, 1.0, p_desired, packed) == pytest.approx(holding, rel=1e-9)
    _, p_nominal = feedforward(0.5, nominal_model().pack(), theta, 0.0, 0.0, 1e5, payload)
    assert p_desired > p_nominal * 1.04  # the force scale alone is 1/0.95; below 0.275 MPa the deficit adds
