"""Gymnasium and stable-baselines3 conventions: registration, rendering, algorithms, logs, versions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.policyfile import load_policy

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("code", [
    "import asvctl, gymnasium; e = gymnasium.make('asvctl/Tracking-v0'); print(e.reset(seed=0)[0].shape)",
    "import gymnasium; e = gymnasium.make('asvctl.rl:asvctl/Tracking-v0'); print(e.reset(seed=0)[0].shape)",
])
def test_gymnasium_make_works_in_a_fresh_interpreter(code):
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "(30,)"


def test_rgb_array_frames_show_the_vessel_and_move_with_it():
    env = gym.make("asvctl/Tracking-v0", scenario="calm", trajectory="line", render_mode="rgb_array")
    assert env.metadata["render_fps"] == 10
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (480, 480, 3) and first.dtype == np.uint8
    orange = np.array([255, 127, 14])  # matplotlib's C1, the hull (alpha 0.8 on white)
    hull = lambda img: np.argwhere(np.abs(img.astype(int) - (0.8 * orange + 0.2 * 255)).sum(-1) < 30)  # noqa: E731
    assert len(hull(first)) > 50
    for _ in range(100):
        env.step(np.array([1.0, 1.0, 0.0, 0.0], np.float32))  # full ahead for 10 s
    later = env.render()
    assert hull(later)[:, 1].mean() > hull(first)[:, 1].mean() + 20  # the hull moved right (+x) in the picture
    from asvctl.errors import InputError
    from asvctl.rl.env import TrackingEnv

    with pytest.raises(InputError, match=r"^unknown render_mode 'ansi'; use None or 'rgb_array'$"):
        TrackingEnv(render_mode="ansi")


def test_record_video_writes_a_video(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("asvctl/Tracking-v0", scenario="calm", render_mode="rgb_array", episode_s=2.0),
                      str(tmp_path / "video"), episode_trigger=lambda k: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(4, np.float32))
        done = term or trunc
    env.close()
    videos = list((tmp_path / "video").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


@pytest.fixture(scope="module", params=["td3", "sac"])
def algo_run(request, tmp_path_factory):
    run = tmp_path_factory.mktemp(request.param) / "r"
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    (run.parent / "head.txt").write_text(head)  # the commit the run starts from
    res = runner.invoke(app, ["train", "--algo", request.param, "--episodes", "3", "--eval-every", "3",
                              "--out", str(run), "--seed", "2"])
    assert res.exit_code == 0, res.output
    return request.param, run


def test_each_algorithm_trains_and_exports_its_actor(algo_run):
    from asvctl.rl.export import algorithm_class

    algo, run = algo_run
    module, meta = load_policy(run / "policy_last.pt")
    assert meta["algo"] == algo and json.loads((run / "config.json").read_text())["algo"] == algo
    model = algorithm_class(algo).load(run / "model_last.zip", device="cpu")
    obs = np.random.default_rng(0).normal(size=(32, model.observation_space.shape[0])).astype(np.float32)
    ours = module(torch.from_numpy(obs)).detach().numpy()
    sb3 = np.stack([model.predict(o, deterministic=True)[0] for o in obs]) * 6.0
    np.testing.assert_allclose(ours, sb3, atol=1e-5)


def test_run_folder_has_sb3_logs_monitor_curve_and_versions(algo_run):
    algo, run = algo_run
    curve = pd.read_parquet(run / "learning_curve.parquet")
    monitor = pd.read_csv(run / "monitor.csv", skiprows=1)  # Monitor's first line is a JSON header
    assert len(monitor) == len(curve) == 3
    np.testing.assert_allclose(monitor["r"].to_numpy(), curve["return"].to_numpy(), rtol=1e-5)
    assert list(monitor["l"]) == list(curve["length"])
    progress = pd.read_csv(run / "logs" / "part1" / "progress.csv")
    assert progress["eval/mean_error_m"].dropna().iloc[-1] == pytest.approx(curve["eval_mean_error"].iloc[-1])
    assert list((run / "logs" / "part1").glob("events.out.tfevents.*"))
    assert (run / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    versions = json.loads((run / "versions.json").read_text())
    from importlib.metadata import version

    for pkg in ("casadi", "scipy", "pandas", "pyarrow", "torch", "stable-baselines3", "gymnasium", "numpy"):
        assert versions[pkg] == version(pkg), pkg
    if (ROOT / ".git").exists():
        assert versions["git"]["commit"] == (run.parent / "head.txt").read_text()


def test_resume_refuses_another_algorithm_and_keeps_its_own(algo_run):
    algo, run = algo_run
    res = runner.invoke(app, ["train", "--resume", str(run), "--episodes", "1", "--algo", "ddpg"])
    assert res.exit_code == 2
    assert f"--algo ddpg contradicts the run being resumed (algo = {algo})" in " ".join(res.output.split())
    res = runner.invoke(app, ["train", "--resume", str(run), "--episodes", "1"])
    assert res.exit_code == 0, res.output
    assert (run / "logs" / "part2" / "progress.csv").is_file()  # the second start logs beside the first
    assert len(pd.read_csv(run / "monitor.csv", skiprows=1)) == 4  # Monitor appended


def test_tensorboard_reads_the_run_folder(algo_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    _, run = algo_run
    acc = EventAccumulator(str(run / "logs" / "part1"))
    acc.Reload()
    assert "eval/mean_error_m" in acc.Tags()["scalars"]
