"""The middle layer's contracts: the env is the loop, the experiment's common random numbers, the defects fixed."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

from asvctl.controllers import make_controller
from asvctl.errors import AsvctlWarning
from asvctl.experiment import Arm, Case, Experiment, repeat_seed
from asvctl.logs import ENV
from asvctl.loop import Loop, run_tracking
from asvctl.metrics import metrics
from asvctl.model import VesselParams
from asvctl.trajectories import make_trajectory


def test_the_gymnasium_env_passes_the_checker_without_warnings():
    from gymnasium.utils.env_checker import check_env

    import asvctl  # noqa: F401  (registers the env)

    env = gym.make("asvctl/Tracking-v0", scenario="calm")
    assert env.spec.max_episode_steps == 300
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert not [w for w in seen if "bound" in str(w.message) or "inf" in str(w.message)], [str(w.message) for w in seen]
    assert np.all(np.isfinite(env.observation_space.high))
    obs, _ = env.reset(seed=1)
    _, _, _, _, info = env.step(np.full(4, 0.5, dtype=np.float32))
    assert {"e_p", "r_p", "heading_error", "thrust_abs_sum", "t"} <= set(info)
    assert info["thrust_abs_sum"] == pytest.approx(4 * 0.5 * 6.0) and info["t"] == pytest.approx(0.1)


def test_the_env_steps_the_same_loop_as_a_tracking_run():
    """A controller's thrusts replayed through Loop.step give the run's states exactly (paper, EKF)."""
    traj = make_trajectory("sinusoid")
    log = run_tracking(make_controller("pid"), traj, scenario="paper", seed=4, duration=4, estimator="ekf")
    loop = Loop(VesselParams(), None, "paper", "ekf")
    seen = loop.reset(log.data[["x_ref", "y_ref", "psi_ref"]].iloc[0].tolist() + [0, 0, 0], 4)
    f = log.data[["f1", "f2", "f3", "f4"]].to_numpy()
    for k in range(len(f)):
        np.testing.assert_array_equal(loop.state, log.data[["x", "y", "psi", "u", "v", "r"]].iloc[k].to_numpy())
        np.testing.assert_array_equal(seen, log.data[["x_est", "y_est", "psi_est", "u_est", "v_est", "r_est"]]
                                      .iloc[k].to_numpy())
        seen = loop.step(f[k])


def test_an_experiment_faces_every_arm_with_the_same_draws():
    """Common random numbers: an arm's run equals a lone run of the same case; two repeats differ."""
    traj = make_trajectory("line")
    arms = [Arm(lambda: make_controller("pid"), "pid"), Arm(lambda: make_controller("pid:kp=[1,1,2]"), "stiff")]
    exp = Experiment.grid(arms, {"line": traj}, plants={"roboat": VesselParams()}, repeats=2, seed=9,
                          scenario="paper", duration=5)
    res = exp.run()
    assert list(res.runs.controller) == ["pid", "stiff", "pid", "stiff"]
    assert list(res.runs.seed) == [repeat_seed(9, 0)] * 2 + [repeat_seed(9, 1)] * 2
    alone = run_tracking(make_controller("pid"), traj, scenario="paper", seed=repeat_seed(9, 1), duration=5)
    assert res.runs.mean_error.iloc[2] == metrics(alone.data).mean_error
    assert res.runs.mean_error.iloc[0] != res.runs.mean_error.iloc[2]
    # the wind on the first step (before the two controllers act differently) is the same draw
    first = [res.logs[(c, "line", "roboat", 0)].data[ENV].iloc[0].to_numpy() for c in ("pid", "stiff")]
    np.testing.assert_array_equal(first[0], first[1])
    assert np.any(first[0] != res.logs[("pid", "line", "roboat", 1)].data[ENV].iloc[0].to_numpy())


def test_each_arm_may_get_its_own_model():
    heavy = VesselParams(m11=18.0, m22=36.0)
    arms = [Arm(lambda: make_controller("pid"), "roboat-model"), Arm(lambda: make_controller("pid"), "heavy", model=heavy)]
    res = Experiment([*arms], [Case(make_trajectory("line"), "line", VesselParams(), 1)], scenario="calm",
                     duration=5).run()
    models = {k[0]: log.meta["vessel"]["m11"] for k, log in res.logs.items()}
    assert models == {"roboat-model": 12.0, "heavy": 18.0}


def test_compare_follows_seed_for_random_sinusoid(tmp_path):
    """Defect: compare drew the same random sinusoid whatever --seed was (track passed the seed)."""
    from asvctl.evaluate import compare

    got = []
    for seed in (1, 2, 1):
        res = compare(["pid"], "random-sinusoid", scenario="calm", repeats=1, seed=seed, duration=2,
                      out_dir=tmp_path / f"c{seed}-{len(got)}")
        got.append(json.dumps(res.settings["trajectory"], sort_keys=True))
    assert got[0] == got[2] and got[0] != got[1]


def test_a_policy_whose_metadata_names_no_estimator_warns_behind_a_filter():
    """Defect: the shipped robust policy records no estimator and gave no warning behind the EKF."""
    ctrl = make_controller("drl", policy="robust")
    assert "estimator" not in ctrl.meta
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        run_tracking(ctrl, make_trajectory("line"), duration=1, estimator="ekf")
    assert any(issubclass(w.category, AsvctlWarning) and "trained on the raw measurements but this run gives it "
               "the ekf estimate" in str(w.message) for w in seen)


PUSH = '''
import numpy as np

from asvctl.effects import PlantEffect


class Push(PlantEffect):
    """A steady 1.5 N push to the north, in the body frame."""

    name = "push"

    def force(self, q, f):
        return np.stack([1.5 * np.cos(q[2]), -1.5 * np.sin(q[2]), np.zeros_like(q[2])])
'''


def test_the_offset_free_nmpc_can_take_the_estimators_disturbance_estimate(tmp_path):
    """One estimate, not two: with the EKF's disturbance state the offset-free NMPC removes a steady push."""
    (tmp_path / "push.py").write_text(PUSH)
    plant = VesselParams(effects=(f"{tmp_path / 'push.py'}:Push",))
    err = {}
    for spec in ("nmpc", "nmpc-offset-free:disturbance_source=estimator"):
        log = run_tracking(make_controller(spec), make_trajectory("line"), plant=plant, model=VesselParams(),
                           scenario="calm", seed=1, duration=40, estimator="ekf")
        err[spec] = metrics(log.data, t_start=20).mean_error
    assert err["nmpc"] > 0.02 and err["nmpc-offset-free:disturbance_source=estimator"] < 0.002, err
    from asvctl.errors import InputError

    with pytest.raises(InputError, match="disturbance_source=estimator needs an estimator with a disturbance "
                                         "estimate in the loop; pass --estimator ekf"):
        run_tracking(make_controller("nmpc-offset-free:disturbance_source=estimator"), make_trajectory("line"),
                     duration=1)


def test_cli_defects_found_as_a_new_user(tmp_path):
    """An excitation run shows no tracking error; long names get a legend; ratios and plurals read right."""
    from typer.testing import CliRunner

    from asvctl.cli import app

    runner = CliRunner()
    res = runner.invoke(app, ["track", "--controller", "excitation", "--duration", "3", "--out",
                              str(tmp_path / "e.parquet")])
    assert res.exit_code == 0 and "follows no reference" in res.output and "mean error" not in res.output
    long = "pid:kp=[1.5,1.5,2.5],ki=[0.05,0.05,0.1]"
    res = runner.invoke(app, ["compare", "pid", long, "--scenario", "calm", "--repeats", "1", "--duration", "3",
                              "--out", str(tmp_path / "c")], terminal_width=80)
    assert res.exit_code == 0, res.output
    assert f"[2] = {long}" in res.output and "(calm, 1 repeat);" in res.output and "0.00x" not in res.output
    assert "failures and compute" in res.output and "chatter" in res.output and "verdict by mean error" in res.output


def test_a_field_log_and_an_identified_vessel_file_claim_only_what_they_know(tmp_path):
    from asvctl.evaluate import track
    from asvctl.identify import identify
    from asvctl.logs import read_log
    from asvctl.model import read_vessel_file, save_vessel

    path = tmp_path / "f.parquet"
    track("excitation", "sinusoid", scenario="paper", duration=120, out=path, field_log=True,
          plant=VesselParams(m11=14.0))
    meta = read_log(path).meta
    assert meta["field_log"] is True and not {"plant", "vessel", "plant_file", "vessel_file"} & set(meta)
    res = identify([path])
    save_vessel(tmp_path / "v.json", res.params, res.to_dict())
    block = read_vessel_file(tmp_path / "v.json")[1]
    assert {"m11", "d33", "actuation_delay"} <= set(block["estimated"])
    assert set(block["assumed"]) == {"a", "b", "f_max", "length", "beam", "mass"}
    assert "thrust_lag" in block["not_identified"] and "dead_band" in block["not_identified"]
    assert set(block["validation_nrmse_after_noise"]) == set(block["validation_nrmse"]) == {"u", "v", "r"}
    assert all(block["validation_nrmse_after_noise"][c] <= block["validation_nrmse"][c] for c in "uvr")
