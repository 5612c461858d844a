"""The estimator stage: the EKF against the true states the simulator logs, the disturbance it estimates."""

import numpy as np
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.controllers import make_controller
from asvctl.disturbances import Scenario, Wind
from asvctl.estimators import EKF, make_estimator
from asvctl.evaluate import compare, run_tracking
from asvctl.logs import EST, MEAS, STATE
from asvctl.trajectories import make_trajectory

runner = CliRunner()


def rmse(a, b):
    return np.sqrt(((a - b) ** 2).mean(axis=0))


def test_the_ekf_estimate_is_closer_to_the_truth_than_the_measurement_under_paper():
    log = run_tracking(make_controller("pid"), make_trajectory("sinusoid"), scenario="paper", seed=3,
                       estimator="ekf")
    d = log.data
    truth, meas, est = d[STATE].to_numpy(), d[MEAS].to_numpy(), d[EST].to_numpy()
    skip = 50  # the first 5 s: the filter converges
    e_meas, e_est = rmse(meas[skip:], truth[skip:]), rmse(est[skip:], truth[skip:])
    assert np.all(e_meas > 0.018)  # the scenario's std 0.02
    assert np.all(e_est[:3] < 0.5 * e_meas[:3])  # pose: at least halved
    assert np.all(e_est[3:] < 0.8 * e_meas[3:])  # velocities: waves push the model around, still better
    assert log.meta["estimator"] == "ekf"


def test_the_ekf_disturbance_state_finds_a_steady_wind_force():
    sc = Scenario("steady-wind", wind=Wind(speed=6.0, direction=1.0)).with_noise(0.01)
    ekf = EKF()
    log = run_tracking(make_controller("pid"), make_trajectory("line"), scenario=sc, seed=1, estimator=ekf,
                       duration=40.0)
    true_force = log.data[["tau_env_x", "tau_env_y", "tau_env_n"]].to_numpy()[-100:].mean(axis=0)
    assert np.abs(true_force[:2]).max() > 0.2  # a push worth estimating
    np.testing.assert_allclose(ekf.disturbance[:2], true_force[:2], atol=0.1 * np.abs(true_force[:2]).max() + 0.03)


def test_no_estimator_gives_the_controller_the_measurement_itself():
    a = run_tracking(make_controller("pid"), make_trajectory("sinusoid"), scenario="paper", seed=2, duration=5.0)
    b = run_tracking(make_controller("pid"), make_trajectory("sinusoid"), scenario="paper", seed=2, duration=5.0,
                     estimator="ekf")
    assert not set(EST) & set(a.data.columns) and a.meta["estimator"] == "none"
    noise = [d.data[MEAS].to_numpy() - d.data[STATE].to_numpy() for d in (a, b)]
    np.testing.assert_allclose(noise[0], noise[1], atol=1e-12)  # the same noise draws
    assert not np.allclose(a.data[["f1", "f2"]].to_numpy(), b.data[["f1", "f2"]].to_numpy())


def test_compare_records_the_estimator_and_every_log_has_the_estimate(tmp_path):
    res = compare(["pid", "nmpc"], "line", repeats=1, duration=3.0, estimator="ekf", out_dir=tmp_path / "c")
    assert res.settings["estimator"] == "ekf"
    from asvctl.logs import read_log

    for p in (tmp_path / "c").glob("*-line-0.parquet"):
        assert set(EST) <= set(read_log(p).data.columns)


def test_unknown_estimators_are_refused():
    with pytest.raises(ValueError, match="unknown estimator 'kalman'; use one of none, ekf"):
        make_estimator("kalman")
    res = runner.invoke(app, ["compare", "pid", "--estimator", "kalman"])
    assert res.exit_code == 2 and "kalman" in res.output and "Traceback" not in res.output


def test_the_training_env_observes_through_the_estimator():
    from asvctl.rl.env import TrackingEnv

    plain, filtered = TrackingEnv(scenario="paper"), TrackingEnv(scenario="paper", estimator="ekf")
    o1, _ = plain.reset(seed=5)
    o2, _ = filtered.reset(seed=5)
    a = np.full(4, 0.1, dtype=np.float32)
    for _ in range(20):
        o1, *_ = plain.step(a)
        o2, *_ = filtered.step(a)
    np.testing.assert_array_equal(plain.loop.state, filtered.loop.state)  # the same vessel and draws
    assert not np.allclose(o1, o2)  # seen through the filter


def _wave_forecast_errors(estimator: str, steps: int = 20, n: int = 700) -> tuple[np.ndarray, np.ndarray]:
    """Under the `paper` waves alone: the rms error [N] (X, Y) of the estimator's forecast ``steps`` ahead and of
    holding its estimate now, both against the wave force the simulator applied ``steps`` later."""
    from asvctl.disturbances import SCENARIOS
    from asvctl.loop import Loop
    from asvctl.model import VesselParams

    loop = Loop(VesselParams(), scenario=Scenario("waves", waves=SCENARIOS["paper"].waves), estimator=estimator)
    loop.reset(np.zeros(6), 0)
    force, now, ahead = [], [], []
    for k in range(n):
        loop.step(np.full(4, 0.3 * np.sin(0.05 * k)))
        force.append(loop.tau_env[:2].copy())
        now.append(loop.estimator.disturbance[:2])
        ahead.append(loop.estimator.forecast(steps + 1)[:2, steps])
    force, now, ahead = (np.array(v)[200:] for v in (force, now, ahead))  # after the filter settles
    return rmse(ahead[:-steps], force[steps:]), rmse(now[:-steps], force[steps:])


def test_the_wave_oscillators_forecast_the_wave_force_two_seconds_ahead():
    """ekf:wave_freq=0.8 (the `paper` waves' modal frequency): its forecast 2 s ahead is much closer to the wave
    force then than the plain EKF's estimate held (what a constant-disturbance NMPC assumes)."""
    held = np.linalg.norm(_wave_forecast_errors("ekf")[1])  # X and Y together (the waves' direction is drawn)
    waves = np.linalg.norm(_wave_forecast_errors("ekf:wave_freq=0.8,dist_walk=0.02")[0])
    assert held > 0.2  # the wave force does change over 2 s
    assert waves < 0.7 * held


def test_without_waves_the_forecast_holds_the_estimate():
    from asvctl.model import VesselParams

    ekf = EKF()
    ekf.reset(VesselParams(), 0.1, np.zeros(6))
    ekf.update(np.array([0.01, 0.0, 0.0, 0.05, 0.0, 0.0]), np.ones(4))
    fc = ekf.forecast(5)
    assert fc.shape == (3, 5) and np.abs(ekf.disturbance).max() > 0
    np.testing.assert_array_equal(fc, np.repeat(ekf.disturbance[:, None], 5, axis=1))


def test_the_ekf_runs_on_a_vessel_with_plug_in_effects():
    """A vessel file whose `effects` is a list (examples/plants/hull.json) keys the filter's cache as well."""
    from pathlib import Path

    from asvctl.model import load_vessel

    vessel = load_vessel(Path(__file__).resolve().parents[1] / "examples" / "plants" / "hull.json")
    for spec in ("ekf", "ukf:wave_freq=0.8"):
        log = run_tracking(make_controller("pid"), make_trajectory("line"), plant=vessel, model=vessel,
                           scenario="paper", seed=1, duration=3, estimator=spec)
        assert np.isfinite(log.data[EST].to_numpy()).all()
