"""Sim-to-real: scenarios, failure metrics, field logs, domain randomisation and its bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from asvctl.disturbances import SCENARIOS, Scenario
from asvctl.errors import InputError
from asvctl.evaluate import metrics, run_tracking
from asvctl.logs import read_log
from asvctl.model import VesselParams
from asvctl.randomize import Randomization, load_randomization
from asvctl.trajectories import Line, Sinusoid

ROOT = Path(__file__).resolve().parents[1]


def _cli(args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "asvctl", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def test_a_steady_current_is_one_key_and_never_drawn_near_zero():
    sc = Scenario.from_dict({"current": {"steady": 0.3, "direction": 0.0}})
    env = sc.make(n=50, seed=3)
    assert np.all(env.current_speed == 0.3)
    for _ in range(100):
        env.advance(0.1, np.zeros((6, 50)))
    assert np.all(env.current_speed == 0.3)
    # an unpowered vessel drifts with it: 0.3 m/s east after the drag has had its time
    log = run_tracking(_Zero(), Line(speed=0.001), scenario=sc, duration=60)
    assert log.data["u"].iloc[-1] == pytest.approx(0.3, abs=2e-3)


class _Zero:
    name = "zero"
    status = ""

    def reset(self, ctx):
        pass

    def act(self, t, q):
        return np.zeros(4)

    def settings(self):
        return {}


def test_the_river_scenario_is_the_papers_field_day():
    river = SCENARIOS["river"]
    assert river.wind.speed == pytest.approx(5.0)  # 18 km/h
    assert river.current.steady == pytest.approx(0.25)
    env = river.make(n=200, seed=0)
    q = np.zeros((6, 200))
    peak = np.zeros(200)
    for _ in range(600):
        env.advance(0.1, q)
        peak = np.maximum(peak, np.abs(env.wave_force()[0]))
    assert np.all(env.current_speed == 0.25)
    assert 1.0 < np.median(peak) < 3.0  # waves under one foot on a 0.9 m hull: about 1-2 N at most


def test_failure_metrics_are_computed_from_the_error_signal():
    t = np.arange(0, 10, 0.1)
    err = np.where(t < 5, 0.1, 1.2)  # half the run within 0.1 m, then 1.2 m off
    df = pd.DataFrame({"t": t, "x": err, "y": 0 * t, "psi": 0 * t, "x_ref": 0 * t, "y_ref": 0 * t,
                       "psi_ref": 0 * t, **{f"f{i}": 0 * t for i in range(1, 5)}})
    m = metrics(df)
    assert m.max_error == pytest.approx(1.2) and m.frac_beyond_half_m == pytest.approx(0.5)
    assert m.left_corridor == 1.0
    assert metrics(df[df.t < 5]).left_corridor == 0.0


def test_compare_summaries_carry_the_failure_columns(tmp_path):
    res = _cli(["compare", "pid", "--repeats", "1", "--duration", "5", "-o", "c"], tmp_path)
    assert res.returncode == 0, res.stderr
    summary = pd.read_csv(tmp_path / "c" / "summary.csv")
    for col in ("max_error", "frac_beyond_half_m", "left_corridor"):
        assert col in summary
    assert "left 1 m" in res.stdout and "corridor" in res.stdout


def test_a_field_log_holds_what_a_boat_logs(tmp_path):
    res = _cli(["track", "-c", "excitation", "-s", "paper", "--duration", "5", "--field-log", "-o", "f.parquet"],
               tmp_path)
    assert res.returncode == 0, res.stderr
    field = read_log(tmp_path / "f.parquet")
    assert field.meta["field_log"] is True and "plant" not in field.meta
    for col in ("u_meas", "current_u", "tau_env_x"):
        assert col not in field.data
    full = run_tracking(__import__("asvctl.controllers", fromlist=["x"]).make_controller("excitation"),
                        Sinusoid(), scenario="paper", duration=5)
    np.testing.assert_allclose(field.data["u"], full.data["u_meas"])  # the measured velocity, not the true one


def test_identify_uses_the_measured_columns(tmp_path):
    from asvctl.controllers import make_controller
    from asvctl.identify import identify

    sc = Scenario(name="noisy", noise_std=(0, 0, 0, 0.02, 0.02, 0.01))
    log = run_tracking(make_controller("excitation"), Sinusoid(), scenario=sc, duration=300)
    log.data.to_parquet(tmp_path / "a.parquet", index=False)
    with_meas = identify([tmp_path / "a.parquet"], model="linear", method="equation")
    true_only = identify([tmp_path / "a.parquet"], model="linear", method="equation", measured="no")
    assert with_meas.measured and not true_only.measured
    err = lambda r: np.abs(r.theta / VesselParams().theta - 1).max()  # noqa: E731
    assert err(true_only) < 0.03  # the noise-free true states: nearly exact
    assert err(with_meas) > 3 * err(true_only)  # the noisy measured ones: stage 1's errors-in-variables bias
    with pytest.raises(InputError, match="no measured columns u_meas, v_meas, r_meas"):
        log.data.drop(columns=["u_meas", "v_meas", "r_meas"]).to_parquet(tmp_path / "b.parquet", index=False)
        identify([tmp_path / "b.parquet"], measured="yes")


# -- randomisation ---------------------------------------------------------------------------------

SPEC = {"scale": {"m11": [0.8, 1.2], "d11": [0.8, 1.2]}, "set": {"thrust_lag": [0.0, 0.4], "actuation_delay": [0, 2]}}


def test_draws_stay_in_their_ranges_and_are_seeded():
    spec = Randomization.from_dict(SPEC)
    a = [spec.draw(np.random.default_rng(1), VesselParams()) for _ in range(3)]
    rng = np.random.default_rng(7)
    draws = [spec.draw(rng, VesselParams()) for _ in range(400)]
    m11 = np.array([p.m11 for p in draws])
    lag = np.array([p.thrust_lag for p in draws])
    delays = {p.actuation_delay for p in draws}
    assert 0.8 * 12 <= m11.min() and m11.max() <= 1.2 * 12 and m11.std() > 0.5
    assert 0 <= lag.min() and lag.max() <= 0.4 and delays == {0, 1, 2}
    assert all(p.m22 == 24.0 for p in draws)  # not in the spec: the model's value
    assert a[0] == a[1] == a[2]  # same generator state, same plant
    half = Randomization.from_dict({**SPEC, "nominal_fraction": 0.5})
    rng = np.random.default_rng(7)
    nominal = sum(half.draw(rng, VesselParams()) == VesselParams() for _ in range(400))
    assert 160 < nominal < 240


@pytest.mark.parametrize("spec, message", [
    ({"scale": {"m11": [1.2, 0.8]}}, "scale.m11 is inverted ([1.2, 0.8]); write [low, high]"),
    ({"scale": {"m11": [-1, 1]}}, "scale.m11 must be > 0, got [-1, 1]"),
    ({"scale": {"f_max": [1, 2]}}, "scale has unknown parameter 'f_max'"),
    ({"set": {"thrust_lag": [0, 20]}}, "thrust_lag must be in [0, 10] s, got 20.0"),
    ({"set": {"reverse_efficiency": [0.5, 1.5]}}, "reverse_efficiency must be in (0, 1], got 1.5"),
    ({"set": {"actuation_delay": [0, 1.5]}}, "set.actuation_delay is a whole number of steps"),
    ({"set": {"dead_band": "small"}}, "set.dead_band must be [low, high], got 'small'"),
    ({"sclae": {}}, "unknown key 'sclae'; a spec has scale, set, around and nominal_fraction"),
    ({"nominal_fraction": 1.0}, "nominal_fraction must be in [0, 1), got 1.0"),
])
def test_bad_specs_are_one_line_errors_and_nothing_is_written(tmp_path, spec, message):
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(spec))
    res = _cli(["train", "--episodes", "1", "--randomize", str(path), "--out", "run"], tmp_path)
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and message in res.stderr, res.stderr
    assert not (tmp_path / "run").exists()


def test_identified_randomisation_uses_the_standard_errors(tmp_path):
    from asvctl.model import save_vessel

    ident = {"standard_errors": {"m11": 1.2, "m22": 2.4, "m33": 0.15, "d11": 0.6, "d22": 0.8, "d33": 0.135}}
    save_vessel(tmp_path / "v.json", VesselParams(), ident)
    spec = load_randomization("identified:2", tmp_path / "v.json")
    assert spec.scale["m11"] == pytest.approx((0.8, 1.2))  # 2 x 10 % either side
    with pytest.raises(InputError, match="needs a vessel file with an identification block"):
        load_randomization("identified:2", None)
    with pytest.raises(InputError, match="K must be a positive number of standard errors"):
        load_randomization("identified:-1", tmp_path / "v.json")
    save_vessel(tmp_path / "plain.json", VesselParams())
    with pytest.raises(InputError, match="has no identification standard errors"):
        load_randomization("identified:2", tmp_path / "plain.json")


def test_randomised_training_records_the_spec_and_evaluates_perturbed_plants(tmp_path, tiny_train):
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(SPEC))
    res = _cli(["train", *tiny_train, "--episodes", "2", "--eval-every", "2", "--randomize", str(path),
                "--out", "run"], tmp_path)
    assert res.returncode == 0, res.stderr
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["randomize"]["scale"]["m11"] == [0.8, 1.2]
    from asvctl.policyfile import load_policy

    _, meta = load_policy(tmp_path / "run" / "policy.pt")
    assert meta["randomize"] == cfg["randomize"]
    plants = Randomization.from_dict(SPEC).evaluation_plants(VesselParams())
    assert len(plants) == 3 and plants[0] == VesselParams() and plants[1] != plants[0]
    assert plants == Randomization.from_dict(SPEC).evaluation_plants(VesselParams())  # fixed


def test_the_env_simulates_a_new_plant_each_episode():
    from asvctl.rl.env import TrackingEnv

    env = TrackingEnv(randomize=SPEC, scenario="calm")
    seen = set()
    for seed in range(5):
        env.reset(seed=seed)
        seen.add(env.plant)
        assert env.loop.plant is env.plant and env.loop.sim.params is env.plant
    assert len(seen) == 5 and all(p.m22 == 24.0 for p in seen)
    # the plant is drawn after the episode's other draws: the same seed gives the same trajectory,
    # start and disturbance seed with and without randomisation
    plain = TrackingEnv(scenario="calm")
    obs_plain = plain.reset(seed=3)[0]
    obs_rand = env.reset(seed=3)[0]
    assert env.traj == plain.traj and env.episode_seed == plain.episode_seed
    assert np.array_equal(obs_plain, obs_rand) and env.plant != plain.params


def test_time_budget_stops_training_cleanly(tmp_path, tiny_train):
    res = _cli(["train", *tiny_train, "--episodes", "100000", "--time-budget", "0.05", "--out", "run"],
               tmp_path, timeout=200)
    assert res.returncode == 0, res.stderr
    assert "time budget of 0.05 min reached" in " ".join(res.stdout.split())
    curve = pd.read_parquet(tmp_path / "run" / "learning_curve.parquet")
    assert curve["wall_s"].iloc[-1] < 0.05 * 60 + 30 and curve["eval_mean_error"].notna().iloc[-1]
    assert (tmp_path / "run" / "policy.pt").is_file()
