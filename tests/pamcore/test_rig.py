import math

import numpy as np
import pytest

from pamcore.controllers import Measurement, Reference, make_controller
from pamcore.rig import STATE_SIZE, SimulatedRig
from pamcore.sim import simulate
from pamcore.trajectory import lift_hold_return


def test_stepwise_rig_matches_the_batch_simulator_without_noise(plant):
    import dataclasses

    quiet = dataclasses.replace(plant, angle_noise_deg=0.0, angle_quantum_deg=0.0, pressure_noise_pa=0.0)
    traj = lift_hold_return(rest_s=1.0, lift_s=3.0, hold_s=1.0, return_s=3.0, final_rest_s=1.0)
    batch = simulate(make_controller("ff+pid"), traj, 23.0, plant=quiet)
    rig = SimulatedRig(quiet, theta=traj.start_rad, payload_kg=23.0, dt=1e-3)
    controller = make_controller("ff+pid")
    pos, vel, acc = traj.sample(batch.t)
    theta = []
    for i in range(batch.t.size):
        theta.append(rig.theta)
        s = rig.sense()
        cmd = controller.update(
            batch.t[i], 1e-3, Reference(pos[i], vel[i], acc[i]), Measurement(s.theta, s.pressure_gauge, 23.0)
        )
        rig.apply(cmd.u)
    assert np.max(np.abs(np.degrees(np.array(theta) - batch.theta))) < 1e-9


def test_payload_ramp(plant):
    rig = SimulatedRig(plant, theta=math.radians(45), payload_kg=0.0, dt=1e-3)
    rig.change_payload(27.0, 2.0)
    for _ in range(1000):
        rig.apply(0.0)
    assert rig.payload_kg == pytest.approx(13.5, abs=0.02)
    for _ in range(1500):
        rig.apply(0.0)
    assert rig.payload_kg == pytest.approx(27.0)
    assert rig.theta < math.radians(45)  # the air spring gave way under the person


def test_stepwise_rig_matches_the_batch_simulator_with_sensor_noise(plant):
    # one sensor and delay pipeline: with the same seed the rig reads the same noisy, quantised angles
    traj = lift_hold_return(rest_s=0.5, lift_s=2.0, hold_s=0.5, return_s=2.0, final_rest_s=0.5)
    batch = simulate(make_controller("ff+fuzzy"), traj, 11.0, plant=plant, seed=5)
    rig = SimulatedRig(plant, theta=traj.start_rad, payload_kg=11.0, dt=1e-3, seed=5)
    controller = make_controller("ff+fuzzy")
    pos, vel, acc = traj.sample(batch.t)
    measured = []
    for i in range(batch.t.size):
        s = rig.sense()
        measured.append(s.theta)
        cmd = controller.update(
            batch.t[i], 1e-3, Reference(pos[i], vel[i], acc[i]), Measurement(s.theta, s.pressure_gauge, 11.0)
        )
        rig.apply(cmd.u)
    assert np.array_equal(np.array(measured), batch.theta_measured)


def test_a_restored_arm_goes_on_exactly_as_the_one_that_stored_it(plant):
    """store/restore: a rig restarted mid-motion (mid payload ramp) continues the same trajectory to the
    last bit, once the transport delay's queue has emptied (a restarted controller begins at the safe output)."""
    rig = SimulatedRig(plant, theta=math.radians(50), payload_kg=11.0, dt=1e-3, seed=3)
    rig.change_payload(30.0, 1.0)
    for k in range(400):
        rig.apply(0.8 * math.sin(k / 50))
    for _ in range(200):
        rig.apply(0.0)  # the delay line holds only zeros now
    state = np.empty(STATE_SIZE)
    rig.store(state)
    twin = SimulatedRig(plant, theta=math.radians(10), payload_kg=0.0, dt=1e-3, seed=3)
    twin.restore(state)
    for k in range(1500):
        u = 0.5 * math.cos(k / 70)
        rig.apply(u)
        twin.apply(u)
        assert (twin.theta, twin.omega, twin.pressure_abs, twin.payload_kg) == (
            rig.theta,
            rig.omega,
            rig.pressure_abs,
            rig.payload_kg,
        )
    assert rig.payload_kg == pytest.approx(30.0)
    assert math.degrees(twin.theta) > 15.0  # it did not start over at rest


def test_restore_refuses_what_is_not_an_arm_state(plant):
    rig = SimulatedRig(plant, theta=0.2, payload_kg=0.0, dt=1e-3)
    good = np.empty(STATE_SIZE)
    rig.store(good)
    rig.restore(good)
    nan_pressure, negative_payload = good.copy(), good.copy()
    nan_pressure[2] = np.nan
    negative_payload[STATE_SIZE - 5] = -1.0  # the payload, first of the five payload fields
    with pytest.raises(ValueError):
        rig.restore(nan_pressure)
    with pytest.raises(ValueError):
        rig.restore(negative_payload)
    with pytest.raises(ValueError):
        rig.restore(np.zeros(5))
    assert rig.theta == 0.2
