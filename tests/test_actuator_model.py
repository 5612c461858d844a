"""The boat's own model: the actuator identified (lag, delay, dead band) and used by the NMPC and the EKF."""

import numpy as np
import pytest

from asvctl.controllers import make_controller
from asvctl.disturbances import load_scenario
from asvctl.identify import identify
from asvctl.logs import write_log
from asvctl.loop import run_tracking
from asvctl.metrics import log_metrics
from asvctl.model import VesselParams, casadi_model_step, model_vector
from asvctl.sim import Simulator
from asvctl.trajectories import make_trajectory

LAGGY = VesselParams(thrust_lag=0.3, actuation_delay=1, dead_band=0.24)


def _log(path, plant, signal, duration, scenario="calm", seed=3):
    log = run_tracking(make_controller(f"excitation:signal={signal}"), make_trajectory("line"), plant=plant,
                       scenario=scenario, seed=seed, duration=duration)
    write_log(path, log.data, log.meta)
    return path


def test_a_multilevel_log_separates_the_lag_from_the_delay_and_finds_the_dead_band(tmp_path):
    """Noise-free, calm: what the structure search finds is the truth, each with an interval around it; the
    vessel file records it, and identify prints it."""
    from typer.testing import CliRunner

    from asvctl.cli import app
    from asvctl.model import read_vessel_file

    log = _log(tmp_path / "a.parquet", LAGGY, "multilevel", 120)
    out = tmp_path / "v.json"
    r = CliRunner().invoke(app, ["identify", str(log), "--max-delay", "2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    params, doc = read_vessel_file(out)
    assert params.actuation_delay == 1  # not the 2-3 steps a lag smears the correlation peak to
    lag = doc["actuator"]["thrust_lag"]
    assert lag["status"] == "estimated"
    assert lag["estimate"] == pytest.approx(0.3, rel=0.02)
    assert lag["interval_95"][0] <= 0.3 <= lag["interval_95"][1]
    band = doc["actuator"]["dead_band"]
    assert band["status"] == "estimated" and band["interval_95"][0] <= 0.24 <= band["interval_95"][1]
    assert params.thrust_lag == pytest.approx(lag["estimate"]) and params.dead_band == band["estimate"]
    np.testing.assert_allclose(params.theta, LAGGY.theta, rtol=0.01)
    assert {"thrust_lag", "dead_band"} <= set(doc["estimated"])
    assert "thrust_lag" not in doc["not_identified"] and doc["structure"]["thrust_lag"] is True
    assert doc["actuator"]["measurement_delay"]["status"] == "not identifiable"
    # every structure tried is recorded with its held-out error; the chosen one has the lowest
    best = min(doc["structure"]["candidates"], key=lambda c: c["heldout_error"])
    assert (best["delay_steps"], best["thrust_lag"]) == (1, True)
    lines = [" ".join(line.split()) for line in r.output.splitlines() if line.startswith("actuator:")]
    assert lines[0].startswith(f"actuator: thrust_lag {lag['estimate']:.4g} s (95 % ["), lines
    assert lines[1].startswith("actuator: input_delay 1 steps"), lines
    r = CliRunner().invoke(app, ["identify", str(log), "--lag", "maybe", "--out", str(tmp_path / "w.json")])
    assert r.exit_code == 2 and "maybe" in r.output and not (tmp_path / "w.json").exists()


def test_a_log_that_cannot_tell_a_lag_from_a_delay_says_so_and_writes_no_lag_as_measured(tmp_path):
    """The multisine stays below 0.5 Hz, where a 0.3 s lag and a longer delay look alike: under the paper's
    wind and waves (this seed) the structure with a lag predicts the held-out data no better."""
    plant = VesselParams(thrust_lag=0.3, actuation_delay=1)
    res = identify([_log(tmp_path / "m.parquet", plant, "multisine", 300, scenario="paper")], max_delay=3)
    lag = res.actuator["thrust_lag"]
    assert lag["status"] == "not distinguishable from 0" and "excitation:signal=multilevel" in lag["reason"]
    doc = res.to_dict()
    assert "thrust_lag" in doc["not_identified"] and "thrust_lag" not in doc["estimated"]
    # a log without small commands cannot show a dead band at all
    prbs = identify([_log(tmp_path / "p.parquet", VesselParams(), "prbs", 60)], max_delay=1)
    assert prbs.actuator["dead_band"]["status"] == "not identifiable"
    assert "0.0 % of the commands" in prbs.actuator["dead_band"]["reason"]


def test_the_prediction_model_is_the_simulators_plant():
    """casadi_model_step (the NMPC's and the Kalman filters' model) against the NumPy plant, one step at a time,
    with lag, quadratic drag and reverse efficiency (commands and speeds away from the smoothing's eps)."""
    plant = VesselParams(thrust_lag=0.25, dq11=6.0, dq22=20.0, dq33=0.3, reverse_efficiency=0.7)
    step = casadi_model_step(0.1, lag=True)
    th = model_vector(plant, "all", 0.1)
    sim = Simulator(plant, load_scenario("calm"), n=1, dt=0.1, backend="numpy")
    rng = np.random.default_rng(1)
    q = np.array([0.0, 0.0, 0.3, 0.4, -0.2, 0.15])
    sim.reset(q, 0)
    x = np.concatenate([q, np.zeros(4), np.zeros(4)])
    for _ in range(30):
        f = rng.choice([-1.0, 1.0], 4) * rng.uniform(1.5, 5.0, 4)
        sim.step(f)
        x = np.asarray(step(x, f, np.zeros(3), th)).ravel()
        np.testing.assert_allclose(x[:6], sim.state[0], rtol=0, atol=1e-4)
    linear = np.asarray(step(np.concatenate([q, np.zeros(8)]), np.full(4, 3.0), np.zeros(3),
                             model_vector(plant, "linear", 0.1))).ravel()
    sim_lin = Simulator(plant.linear(), load_scenario("calm"), n=1, dt=0.1, backend="numpy")
    sim_lin.reset(q, 0)
    sim_lin.step(np.full(4, 3.0))
    np.testing.assert_allclose(linear[:6], sim_lin.state[0], atol=1e-9)


def test_the_nmpc_with_the_whole_model_tracks_a_laggy_delayed_boat_better_than_with_its_linear_part():
    plant = VesselParams(m11=16.8, m22=33.6, m33=2.1, thrust_lag=0.3, actuation_delay=2, dq22=20.0,
                         reverse_efficiency=0.7)
    errors = {}
    for effects in ("all", "linear"):
        log = run_tracking(make_controller(f"nmpc:model_effects={effects}"), make_trajectory("sinusoid"),
                           plant=plant, model=plant, scenario="calm", seed=0, duration=25.0)
        errors[effects] = log_metrics(log).mean_error
    assert errors["all"] < 0.7 * errors["linear"], errors


def test_the_ekf_uses_the_commands_in_flight():
    """A two-step actuation delay: told of it, the EKF's velocity estimate is closer to the truth than not."""
    plant = VesselParams(actuation_delay=2, thrust_lag=0.2)
    errs = {}
    for name, model in (("whole", plant), ("linear", plant.linear())):
        log = run_tracking(make_controller("excitation:signal=multilevel"), make_trajectory("line"), plant=plant,
                           model=model, scenario="paper", seed=5, duration=40.0, estimator="ekf")
        d = log.data
        errs[name] = float(np.sqrt(np.mean((d[["u_est", "v_est", "r_est"]].to_numpy()
                                            - d[["u", "v", "r"]].to_numpy()) ** 2)))
    assert errs["whole"] < 0.8 * errs["linear"], errs


def test_pid_predicts_over_the_delay_and_no_longer_chatters_on_a_sluggish_boat():
    """pid on a boat with a 0.5 s lag and two steps of delay: told of them (a Smith predictor over the commands
    in flight), it tracks; given the linear part only, it oscillates (high-frequency thrust)."""
    plant = VesselParams(m11=22.0, m22=40.0, m33=3.0, thrust_lag=0.5, actuation_delay=2)
    out = {}
    for name, model in (("whole", plant), ("linear", plant.linear())):
        log = run_tracking(make_controller("pid"), make_trajectory("sinusoid"), plant=plant, model=model,
                           scenario="calm", seed=0, duration=30.0)
        out[name] = log_metrics(log)
    assert out["whole"].mean_error < 0.5 * out["linear"].mean_error, out
    assert out["whole"].hf_thrust < out["linear"].hf_thrust


def test_forcing_linear_drag_on_a_boat_with_quadratic_drag_is_named_and_not_on_a_linear_boat(tmp_path):
    """The adequacy check: a ruled-out richer drag model that predicts the held-out data 5 % better is a warning."""
    warned = {}
    for name, plant in (("quadratic", VesselParams(dq11=8.0, dq22=20.0, dq33=0.45)), ("linear", VesselParams())):
        res = identify([_log(tmp_path / f"{name}.parquet", plant, "multilevel", 300, scenario="paper", seed=500)],
                       model="linear", actuator=False)
        warned[name] = [n for n in res.notes if n.startswith("warning: poor held-out fit for this structure")]
    assert len(warned["quadratic"]) == 1 and "--model auto" in warned["quadratic"][0]
    assert warned["linear"] == []


def _field_log(path, plant, scenario, seed, duration=300):
    """What benchmarks/identify_structures.py identifies: a multilevel excitation's field log."""
    from asvctl.disturbances import Scenario
    from asvctl.logs import to_field_log

    sc = Scenario(name="noise", noise_std=load_scenario("paper").noise_std) if scenario == "noise" else scenario
    log = run_tracking(make_controller("excitation:signal=multilevel"), make_trajectory("line"), plant=plant,
                       scenario=sc, seed=seed, duration=duration)
    field = to_field_log(log)
    return write_log(path, field.data, field.meta)


SLUGGISH = VesselParams(m11=22.0, m22=40.0, m33=3.0, d11=4.5, d22=6.0, d33=1.0125, dq11=6.0, dq22=23.5, dq33=0.3,
                        thrust_lag=0.5, reverse_efficiency=0.7, dead_band=0.05, actuation_delay=2)


def test_the_intervals_carry_a_delay_the_log_cannot_tell_from_the_chosen_one(tmp_path):
    """The sluggish boat (2 steps + 0.5 s lag), 300 s in calm water, seed 501: the search keeps 3 steps + 0.37 s,
    the true structure 1.7 % behind in held-out error; conditioned on 3 steps the masses' intervals missed the
    truth (4 of 6 held it); carrying the other structure, all six do, and the notes say which."""
    res = identify([_field_log(tmp_path / "s.parquet", SLUGGISH, "noise", 501)])
    assert res.params.actuation_delay == 3  # the log does not separate them: the wrong one is kept
    assert any(n.startswith("the intervals also cover a 2-step delay with a 0.4") for n in res.notes), res.notes
    held = np.abs(res.theta - SLUGGISH.theta) <= res.interval_factor * res.stderr
    assert held.all(), (res.theta / SLUGGISH.theta - 1, res.stderr / SLUGGISH.theta)


def test_an_actuator_ruled_out_on_a_laggy_boat_is_a_warning_and_not_on_an_ideal_one(tmp_path):
    """--no-actuator with no delay on a boat with a 0.25 s lag and one step of delay: the ruled-out structure
    predicts the held-out data better, and the user is told; on the Roboat (ideal thrusters) nothing is said."""
    laggy = VesselParams(m11=16.8, m22=33.6, m33=2.1, dq11=6.0, dq22=23.5, dq33=0.3, thrust_lag=0.25,
                         reverse_efficiency=0.7, dead_band=0.05, actuation_delay=1)
    warned = {}
    for name, plant in (("laggy", laggy), ("roboat", VesselParams())):
        res = identify([_field_log(tmp_path / f"{name}.parquet", plant, "noise", 502, 120)], actuator=False,
                       max_delay=0)
        warned[name] = [n for n in res.notes if "which --no-actuator rules out" in n]
    assert len(warned["laggy"]) == 1 and "1-step delay with a thrust lag of about 0.2" in warned["laggy"][0], warned
    assert warned["roboat"] == []


def test_a_max_delay_that_keeps_the_right_structure_is_no_warning(tmp_path):
    """--max-delay 0 on a boat with no delay and a 0.4 s lag: the structure kept (no delay, the lag) is the best
    the whole search finds, so nothing is said (a new user's trial: it warned that the kept structure was
    ruled out, "by 100 %")."""
    plant = VesselParams(thrust_lag=0.4)
    res = identify([_field_log(tmp_path / "l.parquet", plant, "noise", 7, 120)], max_delay=0)
    assert res.params.actuation_delay == 0 and abs(res.params.thrust_lag - 0.4) < 0.04
    assert not [n for n in res.notes if "rules out" in n], res.notes
    lo = res.intervals()
    assert all(lo[n][0] >= 0 for n in ("m11", "d11", "d22", "d33"))
