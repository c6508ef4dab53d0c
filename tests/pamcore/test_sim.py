import dataclasses
import math

import numpy as np
import pytest

from pamcore.controllers import make_controller
from pamcore.controllers.gains import FuzzyGains
from pamcore.sim import simulate, simulate_batch
from pamcore.trajectory import lift_hold_return, steps

SHORT = lift_hold_return(rest_s=1.0, lift_s=3.0, hold_s=2.0, return_s=3.0, final_rest_s=1.0)


def test_runs_are_deterministic_for_a_seed(plant):
    a = simulate(make_controller("ff+fuzzy"), SHORT, 23.0, seed=5)
    b = simulate(make_controller("ff+fuzzy"), SHORT, 23.0, seed=5)
    c = simulate(make_controller("ff+fuzzy"), SHORT, 23.0, seed=6)
    assert np.array_equal(a.theta, b.theta)
    assert not np.array_equal(a.theta, c.theta)
    assert a.t.size == 10_000 and a.t[1] - a.t[0] == pytest.approx(1e-3)


def test_batch_equals_single_runs():
    gains = [FuzzyGains(g1=0.45, g2=0.6, h=0.65), FuzzyGains(g1=0.3, g2=0.6, h=1.0)]
    batch = simulate_batch(make_controller("fuzzy"), gains, [11.0, 34.0], SHORT)
    assert batch.theta.shape == (4, 10_000)
    for r, (g, m) in enumerate([(0, 11.0), (0, 34.0), (1, 11.0), (1, 34.0)]):
        single = simulate(make_controller("fuzzy", dataclasses.asdict(gains[g])), SHORT, m)
        assert np.array_equal(batch.theta[r], single.theta)
        assert batch.payload_kg[r] == m


def test_sensor_model(plant):
    r = simulate(make_controller("pid"), SHORT, 11.0, seed=1)
    quantum = math.radians(plant.angle_quantum_deg)
    assert np.allclose(r.theta_measured / quantum, np.round(r.theta_measured / quantum))
    noise = np.degrees(r.theta_measured - r.theta)
    assert np.std(noise) == pytest.approx(math.hypot(0.1, 0.15 / math.sqrt(12)), rel=0.1)
    assert np.std(r.pressure_measured - r.pressure_gauge) == pytest.approx(2000.0, rel=0.05)


def test_valve_transport_delay(plant):
    quiet = dataclasses.replace(plant, angle_noise_deg=0.0, angle_quantum_deg=0.0, pressure_noise_pa=0.0)
    traj = steps(initial_deg=30.0, steps_deg=[(0.5, 45.0)], duration_s=1.0)
    r = simulate(make_controller("pid", {"output_cutoff_hz": 500.0}), traj, 11.0, plant=quiet)
    opened = int(np.nonzero(r.u > 0.1)[0][0])  # first tick past the dead band
    moved = int(np.nonzero(np.abs(np.diff(r.pressure_gauge)) > 1e-6)[0][0]) + 1
    assert moved - opened == round(quiet.valve_delay_s / 1e-3) + 1


def test_at_rest_on_target_the_arm_stays(plant):
    quiet = dataclasses.replace(plant, angle_noise_deg=0.0, angle_quantum_deg=0.0, pressure_noise_pa=0.0)
    traj = steps(initial_deg=60.0, steps_deg=[(1.0, 60.0)], duration_s=3.0)
    r = simulate(make_controller("pid"), traj, 23.0, plant=quiet)
    assert np.max(np.abs(np.degrees(r.theta - r.theta[0]))) < 0.05


def test_payload_change_reaches_the_plant_but_not_the_model():
    from pamcore.trajectory import PayloadChange, PayloadSchedule

    schedule = PayloadSchedule(0.0, (PayloadChange(6.5, 27.0, 2.0),))
    r = simulate(make_controller("ff+pid"), lift_hold_return(), schedule)
    assert r.payload_kg[6000] == 0.0 and r.payload_kg[9000] == 27.0
    sagged = np.degrees(r.theta_desired - r.theta)[8000:9500].max()
    assert sagged > 3.0


def test_delay_line_returns_the_command_of_delay_ticks_ago():
    from pamcore.sensing import delayed_command

    queue = np.zeros(4)  # a delay of 3 ticks
    out = [delayed_command(queue, i, float(i + 1)) for i in range(8)]
    assert out == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
