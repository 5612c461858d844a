"""Training as composed callbacks; the resume rule written once and checked inside train(); train --config."""

from __future__ import annotations

import json
import warnings
from dataclasses import fields, replace

import pandas as pd
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.errors import AsvctlWarning, InputError
from asvctl.rl.train import (CONFIG_GROUPS, RESUME_FREE, EpisodeCallback, TrainConfig, default_callbacks,
                             train)

runner = CliRunner()
TINY = dict(episodes=2, eval_every=2, eval_duration=3.0, learning_starts=30, threads=1, net=(16, 16))


def test_every_field_has_one_group_and_only_the_budget_may_change_on_resume():
    cfg = TrainConfig()
    grouped = [name for g in CONFIG_GROUPS for name in cfg.group(g)]
    assert sorted(grouped) == sorted(f.name for f in fields(TrainConfig))  # each field in exactly one group
    assert set(RESUME_FREE) == {"episodes", "threads", "time_budget", "max_steps", "until_plateau"}
    assert [type(c).__name__ for c in default_callbacks()] == ["TimeBudget", "Evaluation", "SelectPolicy",
                                                                "Plateau", "Checkpoint", "Progress", "EpisodeBudget"]


def test_train_itself_refuses_a_resume_that_changes_the_run(tmp_path):
    run = tmp_path / "r"
    cfg = TrainConfig(**TINY)
    train(cfg, run)
    with pytest.raises(InputError, match=r"learning_rate = 0.5 contradicts the run being resumed .* a resume "
                                         r"changes only episodes, threads, max_steps, time_budget"):
        train(replace(cfg, learning_rate=0.5), run, resume=True)
    res = train(replace(cfg, episodes=2, threads=2), run, resume=True)  # the budget may change
    assert res.episodes == 4
    assert json.loads((run / "config.json").read_text())["episodes"] == 4


def test_a_users_callback_composes_with_the_defaults(tmp_path):
    """An extra concern is one small class; the defaults still evaluate, checkpoint and export."""
    seen = []

    class StopAfterThree(EpisodeCallback):
        def on_episode(self, state, row):
            seen.append((row["episode"], row["eval_mean_error"] == row["eval_mean_error"]))
            return state.episodes < 3

    res = train(TrainConfig(**{**TINY, "episodes": 10}), tmp_path / "r", callbacks=[StopAfterThree()])
    assert res.episodes == 3 and seen == [(1, False), (2, True), (3, False)]
    curve = pd.read_parquet(tmp_path / "r" / "learning_curve.parquet")
    assert list(curve.episode) == [1, 2, 3] and (tmp_path / "r" / "policy.pt").is_file()


def test_a_run_too_short_to_learn_says_so(tmp_path):
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        res = train(TrainConfig(**{**TINY, "learning_starts": 100000}), tmp_path / "r")
    msgs = [str(w.message) for w in got if issubclass(w.category, AsvctlWarning)]
    assert msgs == [f"the run ended after {res.steps} environment steps, before learning_starts (100000): no "
                    "gradient step was taken and the policy is the untrained network; train for more episodes or "
                    "lower learning_starts"]


def test_train_config_file_with_options_over_it(tmp_path):
    (tmp_path / "t.toml").write_text("[train]\nepisodes = 2\neval_every = 2\neval_duration = 3.0\n"
                                     "learning_rate = 0.002\nnet = [16, 16]\nseed = 3\n")
    res = runner.invoke(app, ["train", "--config", str(tmp_path / "t.toml"), "--seed", "4", "--threads", "1",
                              "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())
    assert (cfg["learning_rate"], cfg["net"], cfg["seed"], cfg["episodes"]) == (0.002, [16, 16], 4, 2)
    (tmp_path / "bad.toml").write_text("lr = 1\n")
    bad = runner.invoke(app, ["train", "--config", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "r2")])
    assert bad.exit_code == 2 and "unknown training setting 'lr'" in bad.output
    assert not (tmp_path / "r2").exists()
    both = runner.invoke(app, ["train", "--config", str(tmp_path / "t.toml"), "--resume", str(tmp_path / "r")])
    assert both.exit_code == 2 and "drop --out, --force and --config" in both.output
