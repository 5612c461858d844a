"""Estimators as plug-ins: the registry, specs with settings, a UKF beside the EKF, a user's own file."""

from __future__ import annotations

import inspect
import textwrap

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.controllers import make_controller
from asvctl.errors import InputError
from asvctl.estimators import EKF, ESTIMATOR_NAMES, UKF, Estimator, KalmanSettings, make_estimator
from asvctl.logs import EST, MEAS, STATE
from asvctl.loop import run_tracking
from asvctl.trajectories import make_trajectory

runner = CliRunner()


def test_the_built_ins_are_registered_and_specs_set_their_settings():
    assert ESTIMATOR_NAMES == ("none", "ekf", "ukf")
    assert isinstance(make_estimator("ukf"), UKF) and isinstance(make_estimator("ekf"), EKF)
    ekf = make_estimator("ekf:noise_std=0.05,dist_walk=1")
    assert ekf.settings()["noise_std"] == (0.05,) * 6 and ekf.settings()["dist_walk"] == 1.0
    assert make_estimator("ukf:vel_walk=0.005").settings()["vel_walk"] == (0.005,) * 3  # one for all three too
    with pytest.raises(InputError, match="vel_walk must be 3 numbers"):
        make_estimator("ekf:vel_walk=[1,2]")
    with pytest.raises(InputError, match="vel_walk must be a finite number or 3 of them, got 'nan'"):
        make_estimator("ekf:vel_walk=nan")
    with pytest.raises(InputError, match="estimator 'ekf' has no setting 'walk'; it takes noise_std"):
        make_estimator("ekf:walk=1")
    with pytest.raises(InputError, match="noise_std must be 6 numbers"):
        make_estimator("ekf:noise_std=[1,2]")
    with pytest.raises(InputError, match="unknown estimator 'kalman'; use one of none, ekf, ukf"):
        make_estimator("kalman")


def test_an_estimator_is_never_handed_the_simulated_scenario():
    """What a boat's filter knows: its own settings, the model, the period, the measurements."""
    assert list(inspect.signature(Estimator.reset).parameters) == ["self", "model", "dt", "z0"]
    assert KalmanSettings().noise_std == (0.02,) * 6  # the documented LiDAR-SLAM default


@pytest.mark.parametrize("name", ["ekf", "ukf"])
def test_both_filters_beat_the_raw_measurement_against_the_truth(name):
    """Under the paper's noise (std 0.02) each filter's pose estimate is well inside the measurement's error."""
    log = run_tracking(make_controller("pid"), make_trajectory("sinusoid"), scenario="paper", seed=3, duration=40,
                       estimator=name)
    d = log.data.iloc[50:]
    truth = d[STATE].to_numpy()
    rmse_meas = np.sqrt(((d[MEAS].to_numpy() - truth) ** 2).mean(axis=0))
    rmse_est = np.sqrt(((d[EST].to_numpy() - truth) ** 2).mean(axis=0))
    np.testing.assert_allclose(rmse_meas, 0.02, rtol=0.15)  # the measurement is what the scenario says
    assert np.all(rmse_est[:3] < 0.5 * rmse_meas[:3]), rmse_est
    assert log.meta["estimator"] == name


def test_the_ukf_agrees_with_the_ekf_where_the_model_is_nearly_linear():
    """Same model, same state, same noise: on a slow run the two estimates agree to a fraction of the noise."""
    runs = {n: run_tracking(make_controller("pid"), make_trajectory("line"), scenario="paper", seed=5, duration=20,
                            estimator=n).data for n in ("ekf", "ukf")}
    gap = np.abs(runs["ekf"][EST].to_numpy() - runs["ukf"][EST].to_numpy()).max(axis=0)
    assert np.all(gap[:3] < 0.005), gap


PLUGIN = '''
from dataclasses import dataclass

import numpy as np

from asvctl.estimators import Estimator


@dataclass(frozen=True)
class Settings:
    weight: float = 0.5


class Smoother(Estimator):
    """A toy estimator: an exponential moving average of the measurement."""

    name = "smoother"
    Settings = Settings

    def __init__(self, settings=None):
        self.w = (settings or Settings()).weight

    def reset(self, model, dt, z0):
        self.x = np.asarray(z0, float).copy()
        return self.x.copy()

    def update(self, z, f_prev):
        self.x = self.w * self.x + (1 - self.w) * np.asarray(z, float)
        return self.x.copy()
'''


def test_a_users_estimator_file_runs_through_the_cli(tmp_path):
    """A new contributor's estimator: their own file, named on the command line, nothing registered."""
    (tmp_path / "smooth.py").write_text(textwrap.dedent(PLUGIN))
    out = tmp_path / "t.parquet"
    spec = f"{tmp_path / 'smooth.py'}:Smoother:weight=0.8"
    res = runner.invoke(app, ["track", "--scenario", "paper", "--duration", "5", "--estimator", spec,
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    d = pd.read_parquet(out)
    z = d[MEAS].to_numpy()
    expect = np.empty_like(z)  # the moving average, computed here independently
    expect[0] = z[0]
    for k in range(1, len(z)):
        expect[k] = 0.8 * expect[k - 1] + 0.2 * z[k]
    np.testing.assert_allclose(d[EST].to_numpy(), expect, atol=1e-12)
    bad = runner.invoke(app, ["track", "--estimator", "ekf:noise_std=-1", "--out", str(tmp_path / "b.parquet")])
    assert bad.exit_code == 2 and "estimator setting noise_std must be >= 0, got -1" in bad.output
    assert not (tmp_path / "b.parquet").exists()
