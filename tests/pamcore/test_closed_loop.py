"""pamcore.closed_loop: the one tick that sim, batch, the rig, the estimator's run and replay share."""

import math

import numpy as np
import pytest

from pamcore import closed_loop as cl
from pamcore.arm import gravity_torque_at, joint_geometry, payload_for_gravity_torque
from pamcore.batch import measured_angle
from pamcore.chamber import pressure_rate
from pamcore.controllers import Measurement, Reference, make_controller
from pamcore.controllers import kernel as k
from pamcore.muscle import air_volume
from pamcore.payload_estimate import simulate_with_estimate
from pamcore.plant import derivative
from pamcore.replay import replay
from pamcore.rig import STATE_SIZE, SimulatedRig
from pamcore.sensing import delay_steps, sensor_vector
from pamcore.sim import simulate
from pamcore.trajectory import lift_hold_return
from pamcore.valve import valve_flows

DT = 1e-3
SHORT = lift_hold_return(rest_s=0.3, lift_s=1.5, hold_s=0.5, return_s=1.5, final_rest_s=0.2)
EXACT = 1e-12


def test_the_tick_stepped_from_python_is_sims_run(plant):
    controller = make_controller("ff+fuzzy")
    run = simulate(controller, SHORT, 23.0, plant=plant, dt=DT, seed=7)
    t, theta_d, omega_d, alpha_d = cl.sample_reference(SHORT, DT)
    noise = cl.noise_for(7, t.size)
    x = cl.initial_state(plant, SHORT.start_rad, 23.0)
    queue = cl.delay_line(delay_steps(plant, DT))
    state, terms = np.zeros(k.S_SIZE), np.zeros(k.T_SIZE)
    packed, sensors = plant.pack(), sensor_vector(plant)
    theta, theta_m, u = np.empty(t.size), np.empty(t.size), np.empty(t.size)
    for i in range(t.size):
        theta[i] = x[cl.X_THETA]
        theta_m[i], _, u[i] = cl.tick(
            x, queue, i, noise[i, 0], noise[i, 1], 23.0, packed, sensors, controller.kind,
            controller.gain_vector, state, controller.model_vector, theta_d[i], omega_d[i], alpha_d[i], 23.0,
            terms, DT,
        )  # fmt: skip
    assert np.max(np.abs(theta - run.theta)) <= EXACT
    assert np.max(np.abs(theta_m - run.theta_measured)) <= EXACT
    assert np.max(np.abs(u - run.u)) <= EXACT
    assert not np.allclose(run.theta, run.theta[0])  # the arm did move: the comparison is not of rests


def test_a_rig_stepped_tick_by_tick_is_sim_simulate_with_noise(plant):
    run = simulate(make_controller("ff+pid"), SHORT, 11.0, plant=plant, dt=DT, seed=3)
    rig = SimulatedRig(plant, theta=SHORT.start_rad, payload_kg=11.0, dt=DT, seed=3)
    controller = make_controller("ff+pid")
    _, theta_d, omega_d, alpha_d = cl.sample_reference(SHORT, DT)
    true = np.empty((run.t.size, 3))
    for i in range(run.t.size):
        true[i] = rig.theta, rig.omega, rig.pressure_abs - plant.valve.atmosphere_pa
        s = rig.sense()
        reference = Reference(theta_d[i], omega_d[i], alpha_d[i])
        cmd = controller.update(run.t[i], DT, reference, Measurement(s.theta, s.pressure_gauge, 11.0))
        rig.apply(cmd.u)
    assert np.max(np.abs(true[:, 0] - run.theta)) <= EXACT
    assert np.max(np.abs(true[:, 1] - run.omega)) <= EXACT
    assert np.max(np.abs(true[:, 2] - run.pressure_gauge)) <= EXACT * 1e6  # Pa: the same relative 1e-12


def test_the_batch_kernels_measured_angle_is_sims(plant):
    controller = make_controller("ff+fuzzy")
    run = simulate(controller, SHORT, 34.0, plant=plant, dt=DT, seed=2)
    _, theta_d, omega_d, alpha_d = cl.sample_reference(SHORT, DT)
    out = np.empty(theta_d.size)
    measured_angle(
        plant.pack(), controller.model_vector, controller.kind, controller.gain_vector, theta_d, omega_d, alpha_d,
        34.0, 34.0, cl.noise_for(2, theta_d.size), sensor_vector(plant), delay_steps(plant, DT), DT,
        cl.initial_state(plant, SHORT.start_rad, 34.0), out,
    )  # fmt: skip
    assert np.max(np.abs(out - run.theta_measured)) <= EXACT


def test_the_estimators_run_not_fed_is_the_same_loop(plant):
    run = simulate(make_controller("ff+pid"), SHORT, 30.0, plant=plant, dt=DT, seed=4, model_payload_kg=20.0)
    est = simulate_with_estimate(make_controller("ff+pid"), SHORT, 30.0, 20.0, plant=plant, feed=False, seed=4)
    assert np.max(np.abs(est.theta - run.theta)) <= EXACT
    assert np.max(np.abs(est.theta_measured - run.theta_measured)) <= EXACT


def test_replay_of_a_runs_command_at_its_whole_delay_is_its_plant_path(plant):
    run = simulate(make_controller("ff+pid"), SHORT, 23.0, plant=plant, dt=DT, seed=1)
    theta, pressure = np.empty(run.t.size), np.empty(run.t.size)
    x0 = cl.initial_state(plant, SHORT.start_rad, 23.0)
    replay(plant.pack(), run.u, np.full(run.t.size, 23.0), x0, float(delay_steps(plant, DT)), DT, theta, pressure)
    assert np.max(np.abs(theta - run.theta)) <= EXACT
    assert np.max(np.abs(pressure - run.pressure_gauge)) <= EXACT * 1e6


def test_the_noise_stream_draws_the_realisation_of_its_seed_row_by_row():
    stream = cl.NoiseStream(11)
    rows = np.array([stream.draw() for _ in range(500)])
    assert np.array_equal(rows, cl.noise_for(11, 500))
    assert rows.shape == (500, cl.NOISE_SIZE)


def test_the_initial_state_is_at_rest_holding_the_payload(plant):
    x = cl.initial_state(plant, math.radians(40.0), 23.0)
    assert x.shape == (cl.X_SIZE,) and x[cl.X_OMEGA] == 0.0
    _, alpha, _ = derivative(x[cl.X_THETA], 0.0, x[cl.X_PRESSURE], 0.0, 23.0, plant.pack())
    assert abs(alpha) < 1e-6  # gravity held
    heavier = cl.initial_state(plant, math.radians(40.0), 34.0)
    assert heavier[cl.X_PRESSURE] > x[cl.X_PRESSURE] + 10e3


def test_the_reference_has_one_sample_per_tick(plant):
    t, theta_d, omega_d, alpha_d = cl.sample_reference(SHORT, DT)
    assert t.size == cl.tick_count(SHORT.duration_s, DT) == 4000
    assert theta_d.shape == omega_d.shape == alpha_d.shape == t.shape
    assert theta_d[0] == pytest.approx(SHORT.start_rad) and t[1] - t[0] == pytest.approx(DT)


def test_the_rig_stores_the_plant_state_then_the_payload(plant):
    rig = SimulatedRig(plant, theta=math.radians(30.0), payload_kg=5.0, dt=DT)
    for _ in range(50):
        rig.apply(1.0)
    out = np.full(STATE_SIZE, np.nan)
    rig.store(out)
    assert np.array_equal(out[: cl.X_SIZE], rig.state)
    assert out[cl.X_SIZE] == 5.0 and STATE_SIZE == cl.X_SIZE + 5


def test_eq_3_is_the_plants_pressure_rate_with_the_joint_still(plant):
    p = plant.pack()
    theta, pressure, u = math.radians(35.0), 2.5e5, 1.5
    inflow, outflow = valve_flows(u, pressure, p)
    volume = air_volume(joint_geometry(theta, p)[0], p)
    assert derivative(theta, 0.0, pressure, u, 0.0, p)[2] == pytest.approx(
        pressure_rate(pressure, inflow, outflow, 1.0 / volume, 0.0, p), rel=1e-12
    )


def test_the_payload_from_a_gravity_torque_inverts_it(plant):
    p = plant.pack()
    for sin_theta, m in ((0.3, 0.0), (0.7, 23.0), (1.0, 45.0)):
        assert payload_for_gravity_torque(gravity_torque_at(sin_theta, m, p), sin_theta, p) == pytest.approx(
            m, abs=1e-12
        )
