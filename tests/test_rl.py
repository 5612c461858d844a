"""DRL: environment contracts, training smoke test with resume, export fidelity, the drl controller."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from asvctl.sim import DT
from asvctl.cli import app
from asvctl.controllers import ControlContext, make_controller
from asvctl.errors import PolicyError
from asvctl.evaluate import run_tracking
from asvctl.logs import read_log
from asvctl.model import VesselParams
from asvctl.rl import ENV_ID, register
from asvctl.rl.env import TrackingEnv
from asvctl.policyfile import load_policy
from asvctl.rl.export import export_policy
from asvctl.trajectories import make_trajectory

runner = CliRunner()


def test_env_passes_both_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    register()
    env = gym.make(ENV_ID).unwrapped
    check_env(env, skip_render_check=True)
    sb3_check_env(TrackingEnv(), warn=False)


def _rollout(seed, steps=80):
    env = TrackingEnv()
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return out


def test_seeded_reset_and_step_are_deterministic():
    a, b, c = _rollout(3), _rollout(3), _rollout(4)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])


def test_episode_ends_out_of_bound_with_minus_25():
    env = TrackingEnv(scenario="calm")
    env.reset(seed=0)
    for _ in range(300):
        _, r, term, trunc, info = env.step(np.array([1, 1, 1, 1], np.float32))  # full ahead, off the path
        if term:
            break
    assert term and r == -25.0 and info["e_p"] > 1.0 and not trunc


def test_calm_episode_truncates_at_30_s():
    from asvctl.trajectories import Line

    # a reference that barely moves: an unpowered vessel in calm water stays within the 1 m bound
    env = TrackingEnv(scenario="calm", trajectory=Line(speed=0.001))
    env.reset(seed=0)
    n, term, trunc = 0, False, False
    while not (term or trunc):
        n += 1
        _, _, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert trunc and not term and n == 300 and info["e_p"] < 1.0


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("run") / "r"
    res = runner.invoke(app, ["train", "--episodes", "3", "--eval-every", "3", "--out", str(run), "--seed", "1"])
    assert res.exit_code == 0, res.output
    return run


def test_train_writes_a_complete_run_folder(tiny_run):
    for name in ("config.json", "command.txt", "versions.json", "learning_curve.parquet", "policy.pt",
                 "policy_last.pt", "model_last.zip"):
        assert (tiny_run / name).is_file(), name
    import pandas as pd

    curve = pd.read_parquet(tiny_run / "learning_curve.parquet")
    assert list(curve["episode"]) == [1, 2, 3] and curve["eval_mean_error"].notna().iloc[-1]
    assert json.loads((tiny_run / "config.json").read_text())["seed"] == 1
    assert "asvctl train --episodes 3" in (tiny_run / "command.txt").read_text()
    assert (tiny_run / "policy.pt").stat().st_size < 1_000_000


def test_resume_continues_the_step_count(tiny_run):
    import pandas as pd

    before = pd.read_parquet(tiny_run / "learning_curve.parquet")
    res = runner.invoke(app, ["train", "--episodes", "2", "--resume", str(tiny_run)])
    assert res.exit_code == 0, res.output
    after = pd.read_parquet(tiny_run / "learning_curve.parquet")
    assert list(after["episode"]) == [1, 2, 3, 4, 5]
    assert after["steps"].iloc[3] > before["steps"].iloc[-1]
    # --max-steps counts the whole run: a total at or below what was done is refused, the folder untouched
    done = json.loads((tiny_run / "checkpoint.json").read_text())["steps"]
    stamp = (tiny_run / "model_last.zip").stat().st_mtime_ns
    res = runner.invoke(app, ["train", "--max-steps", str(done), "--resume", str(tiny_run)])
    assert res.exit_code == 2
    assert " ".join(res.output.split()) == (f"error: --max-steps {done} is not above the {done} steps the run has "
                                            "taken (it counts the whole run); give a larger total, or --episodes N "
                                            "for N more episodes")
    assert (tiny_run / "model_last.zip").stat().st_mtime_ns == stamp


def test_exported_policy_equals_the_sb3_actor(tmp_path):
    from stable_baselines3 import DDPG

    env = TrackingEnv()
    model = DDPG("MlpPolicy", env, policy_kwargs={"net_arch": [300, 300]}, seed=0, device="cpu")
    meta = {"f_max": 6.0, "observation": env.obs_cfg.to_dict(), "dt": 0.1}
    export_policy(model, tmp_path / "p.pt", meta)
    scripted = torch.jit.load(str(tmp_path / "p.pt"))
    obs = np.random.default_rng(0).normal(size=(64, env.observation_space.shape[0])).astype(np.float32)
    ours = scripted(torch.from_numpy(obs)).detach().numpy()
    sb3 = np.stack([model.predict(o, deterministic=True)[0] for o in obs]) * 6.0
    np.testing.assert_allclose(ours, sb3, atol=1e-6)
    _, back = load_policy(tmp_path / "p.pt")
    assert back["schema"] == "asvctl.policy/1" and back["f_max"] == 6.0


def test_drl_controller_runs_and_refuses_mismatches(tiny_run, tmp_path):
    out = tmp_path / "d.parquet"
    res = runner.invoke(app, ["track", "--controller", "drl", "--policy", str(tiny_run / "policy.pt"),
                              "--duration", "5", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert read_log(out).meta["controller"]["name"] == "drl"
    ctrl = make_controller("drl", policy=tiny_run / "policy.pt")
    with pytest.raises(PolicyError, match=r"trained for f_max = 6 N but the vessel model has f_max = 4 N"):
        ctrl.reset(ControlContext(VesselParams(f_max=4.0), make_trajectory("sinusoid"), DT))
    # a policy whose observation layout differs is refused
    module, meta = load_policy(tiny_run / "policy.pt")
    meta["observation"]["layout"] = meta["observation"]["layout"][:-1]
    torch.jit.save(module, str(tmp_path / "bad.pt"), _extra_files={"asvctl.json": json.dumps(meta)})
    with pytest.raises(PolicyError, match="observation layout"):
        make_controller("drl", policy=tmp_path / "bad.pt").reset(
            ControlContext(VesselParams(), make_trajectory("sinusoid"), DT))
    res = runner.invoke(app, ["track", "--controller", "drl", "--policy", str(tmp_path / "none.pt")])
    assert res.exit_code == 2 and "does not exist" in res.output
    (tmp_path / "junk.pt").write_text("junk")
    res = runner.invoke(app, ["track", "--controller", "drl", "--policy", str(tmp_path / "junk.pt")])
    assert res.exit_code == 2 and "is not a TorchScript or torch.export policy" in res.output


def test_drl_controller_reproduces_the_env_observation(tiny_run):
    """The controller's observation equals the env's when both see the same states."""
    ctrl = make_controller("drl", policy=tiny_run / "policy.pt")
    log = run_tracking(ctrl, make_trajectory("sinusoid"), scenario="calm", duration=3)
    env = TrackingEnv(scenario="calm", trajectory="sinusoid")
    # the env from the run's start state and disturbance seed: the policy then sees the same observations
    obs, _ = env.reset(seed=0, options={"q0": [*make_trajectory("sinusoid")(0.0)[:3], 0, 0, 0],
                                        "disturbance_seed": 0})
    module, _ = load_policy(tiny_run / "policy.pt")
    f_log = log.data[["f1", "f2", "f3", "f4"]].to_numpy()
    for k in range(len(f_log) - 1):
        f = module(torch.from_numpy(obs)).detach().numpy()
        np.testing.assert_allclose(f, f_log[k], atol=1e-5)
        obs, *_ = env.step((f / 6.0).astype(np.float32))


def test_ctrl_c_leaves_a_usable_checkpoint(tmp_path, tiny_train):
    import signal
    import subprocess
    import sys
    import time

    run = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "asvctl", "train", *tiny_train, "--episodes", "100000",
                             "--eval-every", "2", "--out", str(run)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 120
    while not (run / "checkpoint.json").exists() and time.time() < deadline:  # the first checkpoint: 2 episodes in
        time.sleep(0.1)
    assert (run / "checkpoint.json").exists(), "no checkpoint within 120 s"
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out  # checkpoint kept; the exit says it did not finish
    assert "interrupted, checkpoint saved" in " ".join(out.split())
    for name in ("model_last.zip", "policy.pt", "policy_last.pt", "learning_curve.parquet"):
        assert (run / name).is_file(), name
    module, meta = load_policy(run / "policy_last.pt")
    assert meta["interrupted"] is True
    counters = json.loads((run / "checkpoint.json").read_text())
    import pandas as pd

    curve = pd.read_parquet(run / "learning_curve.parquet")
    assert counters["episodes"] >= 2 and len(curve) == counters["episodes"] == meta["episodes"]
    obs = torch.zeros(1, TrackingEnv().observation_space.shape[0])
    assert module(obs).shape == (1, 4)


def test_the_numpy_forward_equals_torchscript_in_closed_loop():
    """The drl controller runs its network as float32 NumPy; a TorchScript-only run gives the same thrusts."""
    from asvctl.controllers.policy import PolicyController

    class TorchScriptOnly(PolicyController):
        def _forward(self, obs):
            return self._torch_forward(obs)

    fast = PolicyController()
    log = run_tracking(fast, make_trajectory("sinusoid"), scenario="paper", seed=2, duration=30)
    ref = run_tracking(TorchScriptOnly(), make_trajectory("sinusoid"), scenario="paper", seed=2, duration=30)
    assert fast._mlp is not None  # the fast path was taken
    from asvctl.compiled import c_compiler

    assert fast.network == ("compiled" if c_compiler() else "numpy")
    f = ["f1", "f2", "f3", "f4"]
    np.testing.assert_allclose(log.data[f].to_numpy(), ref.data[f].to_numpy(), atol=1e-4)
    np.testing.assert_allclose(log.data[["x", "y"]].to_numpy(), ref.data[["x", "y"]].to_numpy(), atol=1e-5)


@pytest.mark.parametrize("sizes", [[30, 300, 300, 4], [30, 37, 13, 4], [9, 6, 4]])
def test_the_compiled_and_numpy_networks_equal_a_float64_reference(sizes):
    """Both fast forwards of the drl controller on random weights, widths not multiples of the C loop's
    four-input blocks included, against the same MLP in float64 (relu hidden, f_max tanh out)."""
    from asvctl.compiled import c_compiler
    from asvctl.controllers.policy import _compiled_mlp, _numpy_mlp

    rng = np.random.default_rng(3)
    layers = [(rng.normal(0, 1 / np.sqrt(a), (b, a)).astype(np.float32), rng.normal(0, 0.1, b).astype(np.float32))
              for a, b in zip(sizes[:-1], sizes[1:])]
    obs = rng.normal(size=(50, sizes[0])).astype(np.float32)

    def reference(x):
        h = x.astype(np.float64)
        for i, (W, b) in enumerate(layers):
            h = W.astype(np.float64) @ h + b
            h = np.maximum(h, 0.0) if i < len(layers) - 1 else 6.0 * np.tanh(h)
        return h

    want = np.stack([reference(o) for o in obs])
    assert np.abs(want).max() > 1.0  # the outputs are not all near zero
    fast = [_numpy_mlp(layers, 6.0)] + ([_compiled_mlp(layers, 6.0)] if c_compiler() else [])
    for forward in fast:
        got = np.stack([forward(o) for o in obs])
        np.testing.assert_allclose(got, want, rtol=0, atol=6e-5, err_msg=forward.kind)
