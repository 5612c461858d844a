"""The policies shipped in asvctl/data: present, self-describing, and as good as recorded."""

import json

from asvctl.controllers import make_controller
from asvctl.controllers.policy import default_policy_path
from asvctl.evaluate import compare
from asvctl.policyfile import load_policy

DATA = default_policy_path().parent


def test_default_policy_is_shipped_small_and_self_describing():
    path = default_policy_path()
    assert path.is_file() and path.stat().st_size < 1_000_000
    _, meta = load_policy(path)
    assert meta["reward"]["kind"] == "paper" and meta["scenario"]["name"] == "paper"
    assert meta["estimator"] == "ekf" and meta["reward"]["energy_norm"] == "l1" and meta["select"] == "vs:nmpc"
    assert meta["train_config"]["episodes"] >= 100
    record = json.loads((DATA / "default-policy.json").read_text())
    assert record["command"].startswith("asvctl ") and record["seed"] == meta["seed"]
    assert record["seed_selection"]["pick"].endswith(f"seed-{meta['seed']}]")  # the seed the validation picked
    assert make_controller("drl").path == path  # used when --policy is not given
    paper = json.loads((DATA / "paper-policy.json").read_text())
    assert load_policy(DATA / "paper-policy.pt")[1]["seed"] == paper["seed"]


def test_the_default_policy_tracks_better_and_spends_less_than_the_nmpc(tmp_path):
    """The energy round's target: sinusoid, c-curve and line, `paper`, 3 repeats of base seed 1 (repeat
    seeds training never used), the EKF in front of both; the NMPC is run here on the same draws."""
    for traj in ("sinusoid", "c-curve", "line"):
        res = compare(["drl", "nmpc"], traj, scenario="paper", repeats=3, seed=1, estimator="ekf",
                      out_dir=tmp_path / traj)
        agg = res.summary.set_index("controller")
        assert agg.loc["drl", "mean_error"] <= agg.loc["nmpc", "mean_error"], traj
        assert agg.loc["drl", "e_ave"] <= agg.loc["nmpc", "e_ave"], traj


def test_default_policy_meets_the_papers_error_on_unseen_seeds(tmp_path):
    """Default sinusoid, `paper` scenario, 3 repeats whose seeds training never used (base seed 1).

    Two independent references: the paper's DRL figure (0.068 m), and the pid baseline run on the
    same repeats (same disturbance and noise draws, the same estimator) in this very test; for the
    default (EKF) policy and the paper policy (raw measurements).
    """
    for policy, estimator in (("default", "ekf"), ("paper", "none")):
        res = compare(["drl", "pid"], "sinusoid", scenario="paper", repeats=3, seed=1, policy=policy,
                      estimator=estimator, out_dir=tmp_path / policy)
        agg = res.summary.set_index("controller")
        assert agg.loc["drl", "mean_error"] <= 0.068
        assert agg.loc["drl", "mean_error"] <= 1.5 * agg.loc["pid", "mean_error"]
        runs = res.runs.pivot(index="repeat", columns="controller", values="mean_error")
        assert (runs["drl"] <= 2.0 * runs["pid"]).all()  # on every repeat, not only on average


def test_the_robust_policy_is_shipped_by_name_and_holds_up_under_lag(tmp_path):
    """The issue's targets, against the paper policy (the default before the energy round) on the same repeats."""
    from dataclasses import replace

    from asvctl.evaluate import metrics, repeat_seed, run_tracking
    from asvctl.model import VesselParams
    from asvctl.trajectories import make_trajectory

    robust = make_controller("drl", policy="robust")
    assert robust.path == DATA / "robust-policy.pt" and robust.path.stat().st_size < 1_000_000
    assert robust.meta["randomize"]["set"]["thrust_lag"] == [0.0, 0.45]
    record = json.loads((DATA / "robust-policy.json").read_text())
    assert "--randomize examples/randomize.json" in record["command"]
    paper = json.loads((DATA / "paper-policy.json").read_text())
    assert f"--max-steps {paper['steps_trained']}" in record["command"]  # the paper policy's step budget

    def error(policy, plant):
        return sum(metrics(run_tracking(make_controller("drl", policy=policy), make_trajectory("sinusoid"),
                                        plant=plant, model=VesselParams(), scenario="paper",
                                        seed=repeat_seed(1, r)).data).mean_error for r in range(3)) / 3

    lag = replace(VesselParams(), thrust_lag=0.4)
    assert error("robust", lag) <= 0.025
    assert error("robust", lag) <= 0.7 * error("paper", lag)
    assert error("robust", VesselParams()) <= 1.2 * error("paper", VesselParams())
