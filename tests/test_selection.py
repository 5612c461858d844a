"""Which evaluated policy a training run keeps (``select``), and the drl controller's action filter."""

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asvctl.controllers import ControlContext, make_controller
from asvctl.errors import InputError
from asvctl.evaluate import metrics, run_tracking
from asvctl.model import VesselParams
from asvctl.observation import ObservationBuilder
from asvctl.policyfile import load_policy
from asvctl.rl.train import EVAL_SEEDS, TrainConfig, eval_trajectories, train
from asvctl.sim import DT
from asvctl.trajectories import make_trajectory

# learning starts at once, so every evaluation sees another actor; 5 s evaluation runs keep it quick
TINY = dict(eval_every=2, learning_starts=20, eval_duration=5.0, threads=1, seed=3)


def _pid_on_the_held_out_set(duration: float) -> tuple[float, float]:
    """The pid baseline's held-out error and E_ave, computed here from run_tracking and metrics."""
    runs = [metrics(run_tracking(make_controller("pid"), traj, scenario="paper", seed=seed, duration=duration).data)
            for traj, seed in zip(eval_trajectories(), EVAL_SEEDS)]
    return float(np.mean([m.mean_error for m in runs])), float(np.mean([m.e_ave for m in runs]))


def test_select_vs_a_baseline_keeps_the_policy_with_the_smallest_worse_ratio_across_a_resume(tmp_path):
    run = tmp_path / "r"
    train(TrainConfig(episodes=4, select="vs:pid", **TINY), run)
    train(TrainConfig(episodes=4, select="vs:pid", **TINY), run, resume=True)  # policy.pt must survive worse evals

    err_b, e_b = _pid_on_the_held_out_set(TINY["eval_duration"])
    _, meta = load_policy(run / "policy.pt")
    assert meta["select"] == "vs:pid"
    assert meta["select_baseline"]["eval_mean_error"] == pytest.approx(err_b, rel=1e-12)
    assert meta["select_baseline"]["eval_e_ave"] == pytest.approx(e_b, rel=1e-12)

    curve = pd.read_parquet(run / "learning_curve.parquet").dropna(subset=["eval_mean_error"])
    assert list(curve["episode"]) == [2, 4, 6, 8]
    scores = np.maximum(curve["eval_mean_error"] / err_b, curve["eval_e_ave"] / e_b)
    chosen = curve.iloc[int(np.argmin(scores.to_numpy()))]
    assert meta["episodes"] == chosen["episode"]
    assert meta["eval_score"] == pytest.approx(scores.min(), rel=1e-12)
    assert meta["eval_mean_error"] == pytest.approx(chosen["eval_mean_error"], rel=1e-12)
    # the evaluations differ, so the choice is a real one
    assert scores.nunique() == len(scores)


def test_select_error_keeps_the_lowest_held_out_error(tmp_path):
    res = train(TrainConfig(episodes=6, **TINY), tmp_path / "r")
    curve = pd.read_parquet(tmp_path / "r" / "learning_curve.parquet").dropna(subset=["eval_mean_error"])
    _, meta = load_policy(tmp_path / "r" / "policy.pt")
    best = curve.iloc[int(np.argmin(curve["eval_mean_error"].to_numpy()))]
    assert meta["select"] == "error" and "select_baseline" not in meta
    assert meta["episodes"] == best["episode"] and res.best_eval_error == best["eval_mean_error"]


@pytest.mark.parametrize("select, message", [
    ("best", "select must be 'error' or 'vs:CONTROLLER' (e.g. vs:nmpc), got 'best'"),
    ("vs:drl", "select vs:drl would need a policy file"),
    ("vs:nope", "select vs:nope: unknown controller 'nope'"),
    (3, "select must be 'error' or 'vs:CONTROLLER' (e.g. vs:nmpc), got 3"),
])
def test_bad_selections_are_refused(select, message):
    with pytest.raises(InputError) as info:
        TrainConfig(select=select)
    assert str(info.value).startswith(message)


def _states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 6))
    q[:, :2] = rng.normal(scale=0.3, size=(n, 2))
    q[:, 2] = rng.uniform(-math.pi, math.pi, n)
    q[:, 3:] = rng.normal(scale=0.1, size=(n, 3))
    return q


@pytest.mark.parametrize("alpha", [0.0, 0.4])
def test_the_action_filter_blends_the_previous_command_and_feeds_the_filtered_one_back(alpha):
    """f_k = alpha f_(k-1) + (1 - alpha) net(obs_k), where obs_k holds f_(k-1) / f_max, from a zero start."""
    import torch

    from asvctl.policyfile import check_meta

    traj = make_trajectory("sinusoid")
    ctrl = make_controller("drl", action_filter=alpha)
    ctrl.reset(ControlContext(VesselParams(), traj, DT))
    module, meta = load_policy(ctrl.path)
    obs_builder = ObservationBuilder(check_meta(meta, ctrl.path, f_max=6.0, dt=DT), DT)
    f_prev = np.zeros(4)
    for k, q in enumerate(_states(30, 0)):
        t = k * DT
        obs = obs_builder.reset(q, traj(t)) if k == 0 else obs_builder(q, traj(t), f_prev / 6.0)
        with torch.inference_mode():
            raw = module(torch.from_numpy(obs)).numpy().astype(float)
        expected = alpha * f_prev + (1 - alpha) * raw
        np.testing.assert_allclose(ctrl.act(t, q), expected, atol=1e-4)
        f_prev = expected
    assert ctrl.settings()["action_filter"] == alpha


def test_a_policy_run_behind_another_estimator_than_its_training_gets_one_warning_line(tmp_path, capsys):
    import json

    import torch

    from asvctl.cli import run
    from asvctl.controllers.policy import default_policy_path

    module, meta = load_policy(default_policy_path())
    meta["estimator"] = "ekf"
    torch.jit.save(module, str(tmp_path / "ekf.pt"), _extra_files={"asvctl.json": json.dumps(meta)})
    argv = ["compare", "drl", "--policy", str(tmp_path / "ekf.pt"), "--duration", "1", "--repeats", "2"]
    assert run([*argv, "--out", str(tmp_path / "a")]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]
    assert warned == [f"warning: {tmp_path / 'ekf.pt'} was trained on the ekf estimate but this run gives it the raw "
                      "measurements; pass --estimator ekf to run it as trained"]
    assert run([*argv, "--estimator", "ekf", "--out", str(tmp_path / "b")]) == 0
    assert "warning:" not in capsys.readouterr().err


@settings(max_examples=150, deadline=None)
@given(select=st.one_of(st.text(max_size=12), st.text(max_size=10).map(lambda t: "vs:" + t),
                        st.sampled_from(["error", "vs:nmpc", "vs:pid", "vs:pid:kp=[1,1,2]", "vs:drl"])))
def test_any_select_text_is_taken_or_refused_in_one_line(select):
    try:
        cfg = TrainConfig(select=select)
    except InputError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(("select must be", "select vs:", "select 'vs:", 'select "vs:'))
    else:
        assert cfg.select == "error" or cfg.select.startswith("vs:")
