import dataclasses

import numpy as np
import pytest
from scipy.signal import butter, filtfilt

from pamcore.batch import MAX_DEG, NU, OMEGA, RMS_DEG, filtfilt2, score_runs
from pamcore.controllers import make_controller
from pamcore.controllers.gains import FuzzyGains, PIDGains, pack
from pamcore.metrics import CURVATURE_CUTOFF_HZ, score_batch
from pamcore.plant import default_plant, rig_like_plant
from pamcore.sim import simulate, simulate_batch
from pamcore.trajectory import lift_hold_return

SHORT = lift_hold_return(rest_s=1.0, lift_s=2.0, hold_s=1.0, return_s=2.0, final_rest_s=1.0)


def test_filtfilt_equals_scipy():
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.standard_normal(500))
    b, a = butter(2, 5.0, fs=1000.0)
    from scipy.signal import lfilter_zi

    ext = np.empty(x.size + 18)
    ours = filtfilt2(b, a, lfilter_zi(b, a), x, ext)
    assert np.allclose(ours, filtfilt(b, a, x), rtol=0, atol=1e-10 * np.max(np.abs(x)))


def test_scores_equal_the_batch_simulator_scored_by_metrics():
    gains = [FuzzyGains(g1=0.45, g2=0.6, h=0.65), FuzzyGains(g1=0.3, g2=0.6, h=1.2), FuzzyGains(g1=0.9, g2=0.6, h=0.4)]
    payloads = [11.0, 34.0]
    c = make_controller("fuzzy")
    batch = simulate_batch(c, gains, payloads, SHORT)
    ref = score_batch(batch.t, batch.theta_desired, batch.theta_measured, curvature_cutoff_hz=CURVATURE_CUTOFF_HZ)
    rows = np.repeat(np.stack([pack(g) for g in gains]), 2, axis=0)
    m = score_runs(c.kind, c.model_vector, rows, [default_plant()], np.zeros(6, int), np.tile(payloads, 3), SHORT)
    for col, name in ((NU, "nu"), (OMEGA, "omega"), (RMS_DEG, "rms_error_deg"), (MAX_DEG, "max_error_deg")):
        assert m[:, col] == pytest.approx(getattr(ref, name), rel=1e-9)


def test_each_run_has_its_own_plant_and_the_order_does_not_matter():
    c = make_controller("pid")
    plants = [default_plant(), rig_like_plant(), dataclasses.replace(default_plant(), inertia_scale=1.5)]
    rows = np.stack([pack(PIDGains(k_p=k)) for k in (1.0, 1.4, 2.0)])
    m = score_runs(c.kind, c.model_vector, rows, plants, np.array([0, 1, 2]), np.array([23.0, 23.0, 11.0]), SHORT)
    # run 1 alone, on the rig-like plant, through the single-run simulator
    single = simulate(make_controller("pid", {"k_p": 1.4}), SHORT, 23.0, plant=rig_like_plant())
    e = single.theta_desired - single.theta_measured
    assert m[1, RMS_DEG] == pytest.approx(np.degrees(np.sqrt(np.mean(e**2))), rel=1e-12)
    flipped = score_runs(
        c.kind, c.model_vector, rows[::-1], plants, np.array([2, 1, 0]), np.array([11.0, 23.0, 23.0]), SHORT
    )
    assert np.array_equal(flipped[::-1], m)


def test_bad_indices_are_refused():
    c = make_controller("pid")
    with pytest.raises(ValueError, match="plant_index"):
        score_runs(
            c.kind, c.model_vector, np.stack([c.gain_vector]), [default_plant()], np.array([1]), np.array([1.0]), SHORT
        )
