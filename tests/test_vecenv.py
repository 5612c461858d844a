"""``train --n-envs N``: N episodes at once on one batched simulator (asvctl/rl/vecenv.py).

The batch is checked against the single environment it batches (same trajectory, start and thrusts: the
same observations, rewards and episode ends), its restart of one vessel against a fresh one-vessel
simulator, and the training run it drives against what a run folder must hold.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.disturbances import Current, Scenario, Wind
from asvctl.errors import InputError
from asvctl.rl.env import TrackingEnv
from asvctl.rl.train import TrainConfig
from asvctl.rl.vecenv import BatchTrackingEnv
from asvctl.sim import Simulator

runner = CliRunner()


@pytest.mark.parametrize("history, integral, reward", [(2, True, "paper"), (1, False, "simple")])
def test_each_row_is_the_single_environment_it_batches(history, integral, reward):
    template = TrackingEnv(scenario="calm", history=history, integral=integral, reward=reward)
    batch = BatchTrackingEnv(template, 3, seed=5)
    obs = batch.reset()
    singles, firsts = [], []
    for i in range(3):  # the same episode, run by TrackingEnv on its own
        env = TrackingEnv(scenario="calm", trajectory=batch.trajectories[i], history=history, integral=integral,
                          reward=reward)
        firsts.append(env.reset(seed=0, options={"q0": batch.loop.state[i]})[0])
        singles.append(env)
    np.testing.assert_allclose(obs, np.stack(firsts), atol=1e-6)
    rng = np.random.default_rng(1)
    alive = np.ones(3, bool)
    for _ in range(60):  # gentle random thrusts: some rows may leave the bound and end early
        a = rng.uniform(-0.4, 0.4, (3, 4)).astype(np.float32)
        obs, rew, done, infos = batch.step(a)
        for i, env in enumerate(singles):
            if not alive[i]:
                continue
            o, r, term, trunc, _ = env.step(a[i])
            np.testing.assert_allclose(rew[i], r, rtol=1e-5, atol=1e-6)
            assert done[i] == (term or trunc)
            if done[i]:
                np.testing.assert_allclose(infos[i]["terminal_observation"], o, atol=1e-5)
                assert infos[i]["TimeLimit.truncated"] == trunc
                alive[i] = False
            else:
                np.testing.assert_allclose(obs[i], o, atol=1e-5)


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_a_restarted_vessel_moves_as_a_fresh_one_vessel_simulator_seeded_alike(backend):
    # wind and a steady current only: no per-step draws, so the directions drawn from the seed decide everything
    sc = Scenario("steady", wind=Wind(speed=3.0), current=Current(steady=0.2))
    batch = Simulator(scenario=sc, n=4, backend=backend)
    batch.reset(np.zeros(6), seed=1)
    lone = Simulator(scenario=sc, n=1, backend=backend)
    q0 = np.array([1.0, -2.0, 0.3, 0.1, 0.0, 0.0])
    f = np.array([1.0, 2.0, -0.5, 0.5])
    for _ in range(5):
        batch.step(np.tile(f, (4, 1)))
    batch.restart(2, q0, seed=77)
    lone.reset(q0, seed=77)
    for _ in range(20):
        batch.step(np.tile(f, (4, 1)))
        lone.step(f)
    np.testing.assert_allclose(batch.state[2], lone.state[0], atol=1e-12)
    assert not np.allclose(batch.state[1], lone.state[0], atol=1e-3)  # the others went on with their own draws


def test_train_n_envs_writes_a_run_that_resumes_and_repeats(tmp_path, tiny_train):
    args = ["train", "--episodes", "8", "--n-envs", "4", "--train-freq", "1", "--eval-every", "4", *tiny_train]
    for name in ("a", "b"):
        res = runner.invoke(app, [*args, "--out", str(tmp_path / name)])
        assert res.exit_code == 0, res.output
    a, b = (pd.read_parquet(tmp_path / n / "learning_curve.parquet") for n in ("a", "b"))
    pd.testing.assert_frame_equal(a.drop(columns="wall_s"), b.drop(columns="wall_s"))  # same seed, same run
    assert list(a["episode"]) == list(range(1, 9))
    assert a["steps"].is_monotonic_increasing and (a["steps"] % 4 == 0).all()  # four episodes step together
    assert a["eval_mean_error"].notna().sum() == 2
    assert len(set(a["episode_seed"])) == 8
    assert json.loads((tmp_path / "a" / "config.json").read_text())["n_envs"] == 4
    monitor = pd.read_csv(tmp_path / "a" / "monitor.csv", skiprows=1)
    assert len(monitor) == 8 and sorted(monitor["l"]) == sorted(a["length"])
    assert "--n-envs 4" in (tmp_path / "a" / "command.txt").read_text()
    res = runner.invoke(app, ["train", "--episodes", "4", "--resume", str(tmp_path / "a")])
    assert res.exit_code == 0, res.output
    after = pd.read_parquet(tmp_path / "a" / "learning_curve.parquet")
    assert list(after["episode"]) == list(range(1, 13)) and after["steps"].iloc[8] > a["steps"].iloc[-1]


@pytest.mark.parametrize("extra, message", [
    (["--randomize", "examples/randomize.json"], "error: --n-envs above 1 does not randomise the plant yet; drop "
                                                  "--randomize or use --n-envs 1\n"),
    (["--estimator", "ekf"], "error: --n-envs above 1 runs without an estimator yet; drop --estimator or use "
                             "--n-envs 1\n"),
    (["--base", "pid"], "error: --n-envs above 1 does not run a hybrid's base controller yet; drop --base or use "
                        "--n-envs 1\n"),
])
def test_what_the_batch_does_not_do_yet_is_refused_in_one_line(tmp_path, extra, message):
    res = runner.invoke(app, ["train", "--n-envs", "4", *extra, "--out", str(tmp_path / "r")])
    assert res.exit_code == 2
    assert res.output == message
    assert not (tmp_path / "r").exists()
    with pytest.raises(InputError, match="n_envs must be"):
        TrainConfig(n_envs=0)


def test_a_vessel_with_plug_in_effects_is_not_restarted_half_way():
    from pathlib import Path

    from asvctl.model import load_vessel

    hull = load_vessel(Path(__file__).resolve().parents[1] / "examples" / "plants" / "hull.json")  # a plug-in effect
    sim = Simulator(hull, n=2)
    sim.reset(np.zeros(6), seed=0)
    before = sim.state
    with pytest.raises(InputError, match="cannot restart a vessel with plug-in plant effects; use one environment"):
        sim.restart(0, np.ones(6), seed=1)
    np.testing.assert_array_equal(sim.state, before)  # refused before anything changed


def test_a_refusal_found_while_building_the_batch_leaves_a_forced_folder_alone(tmp_path):
    """--force deletes the old run only once everything that can fail before training has passed (the batch's
    plug-in effect refusal included); a whole-number float from a config file is taken as the integer."""
    from pathlib import Path

    old = tmp_path / "old"
    old.mkdir()
    (old / "keep.txt").write_text("an earlier run")
    hull = Path(__file__).resolve().parents[1] / "examples" / "plants" / "hull.json"
    res = runner.invoke(app, ["train", "--n-envs", "4", "--vessel", str(hull), "--force", "--out", str(old)])
    assert res.exit_code == 2
    assert res.output == ("error: a batched environment cannot restart a vessel with plug-in plant effects; use one "
                          "environment (--n-envs 1)\n")
    assert (old / "keep.txt").read_text() == "an earlier run"
    assert TrainConfig.from_dict({"n_envs": 4.0, "train_freq": 1.0}).n_envs == 4


def test_episodes_ending_in_one_batch_step_are_evaluated_once(tmp_path, tiny_train):
    """16 rows, an evaluation due at every episode: the network is evaluated once per batch step, not once per
    episode that ended in it (each evaluation row has its own step count)."""
    res = runner.invoke(app, ["train", "--episodes", "18", "--n-envs", "16", "--eval-every", "1", *tiny_train,
                              "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    curve = pd.read_parquet(tmp_path / "r" / "learning_curve.parquet")
    evaluated = curve[curve["eval_mean_error"].notna()]
    assert len(evaluated) >= 2 and evaluated["steps"].is_unique
    assert len(evaluated) == curve["steps"].nunique()  # one per batch step in which an episode ended
