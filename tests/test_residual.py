"""The learned residual model: its file read without asvctl, the simulator and the NMPC's model adding the
same force, identify keeping it where the grey-box model lacks a force and not where it does not."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.errors import VesselFileError
from asvctl.identify import judge_residual, load_pieces
from asvctl.model import (VesselParams, body_rhs, casadi_model_step, model_vector, read_vessel_file, residual_hidden,
                          thrust_to_tau)
from asvctl.residual import ResidualModel, read
from asvctl.sim import Simulator

ROOT = Path(__file__).resolve().parents[1]
HULL = ROOT / "examples" / "plants" / "hull.json"
runner = CliRunner()


def random_residual(seed=0, hidden=16, size=0.3) -> ResidualModel:
    rng = np.random.default_rng(seed)
    return ResidualModel([0.3, 0.1, 0.2], [1.0, 2.0, 0.5], rng.normal(size=(hidden, 3)), rng.normal(size=hidden),
                         size * rng.normal(size=(3, hidden)))


def formula(doc: dict, z: np.ndarray) -> np.ndarray:
    """The file's formula, from its JSON alone: force = out_scale * (W2 @ (tanh(W1 @ (z / in_scale) + b1) - tanh(b1)))."""
    W1, b1, W2 = np.array(doc["W1"]), np.array(doc["b1"]), np.array(doc["W2"])
    hidden = np.tanh(W1 @ (z / np.array(doc["in_scale"])) + b1) - np.tanh(b1)
    return np.array(doc["out_scale"]) * (W2 @ hidden)


def test_the_file_holds_its_formula_and_reads_back(tmp_path):
    res = random_residual()
    path = tmp_path / "v.residual.json"
    path.write_text(res.to_json())
    doc = json.loads(path.read_text())
    assert doc["schema"] == "asvctl.residual/1" and doc["inputs"] == ["u_r", "v_r", "r"]
    assert "tanh" in doc["formula"]
    back = read(path)
    for z in np.random.default_rng(1).normal(scale=0.4, size=(20, 3)):
        np.testing.assert_allclose(back.force(*z), formula(doc, z), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(back.force(0.0, 0.0, 0.0), 0.0, atol=1e-15)  # no force on a hull at rest
    assert back.digest == res.digest


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("W2"), "is missing W2"),
    (lambda d: d.update(W1=[[1.0, 2.0]]), "W1 must be (H, 3)"),
    (lambda d: d.update(out_scale=[1.0, -1.0, 1.0]), "in_scale and out_scale must be positive"),
    (lambda d: d.update(b1=["a"] * 16), "must be numbers"),
    (lambda d: d.update(schema="x"), "lacks \"schema\": \"asvctl.residual/1\""),
])
def test_a_bad_residual_file_is_one_line(tmp_path, change, message):
    doc = json.loads(random_residual().to_json())
    change(doc)
    (tmp_path / "v.residual.json").write_text(json.dumps(doc))
    vessel = {"schema": "asvctl.vessel/1", **{k: v for k, v in VesselParams().to_dict().items()}, "residual": "v.residual.json"}
    (tmp_path / "v.json").write_text(json.dumps(vessel))
    with pytest.raises(VesselFileError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_vessel_file(tmp_path / "v.json")
    out = runner.invoke(app, ["track", "--vessel", str(tmp_path / "v.json"), "--duration", "1",
                              "--out", str(tmp_path / "t.parquet")])
    assert out.exit_code == 2 and message.split(" (")[0] in out.output and "Traceback" not in out.output
    assert not (tmp_path / "t.parquet").exists()


@pytest.mark.parametrize("value, message", [("gone.residual.json", "residual model file .*gone.residual.json does not exist"),
                                            (5, "residual must name a residual model file .a string., got 5"),
                                            ("", "residual must name a residual model file")])
def test_a_vessel_file_naming_a_missing_residual_says_so(tmp_path, value, message):
    vessel = {"schema": "asvctl.vessel/1", **VesselParams().to_dict(), "residual": value}
    (tmp_path / "v.json").write_text(json.dumps(vessel))
    with pytest.raises(VesselFileError, match=message):
        read_vessel_file(tmp_path / "v.json")


def test_the_simulator_adds_the_residual_force():
    """The NumPy backend's RK4 against scipy's adaptive integration of the body dynamics plus the file's formula."""
    res = random_residual(size=1.0)
    doc = json.loads(res.to_json())
    p = VesselParams(residual=res)
    f = np.array([2.0, 1.0, -1.0, 0.5])
    X, Y, N = thrust_to_tau(*f, p)

    def ode(_t, y):
        u, v, r = y[3:]
        g = formula(doc, np.array([u, v, r]))
        c, s = math.cos(y[2]), math.sin(y[2])
        return [c * u - s * v, s * u + c * v, r,
                (X + p.m22 * v * r - p.d11 * u + g[0]) / p.m11,
                (Y - p.m11 * u * r - p.d22 * v + g[1]) / p.m22,
                (N - (p.m22 * v * u - p.m11 * u * v) - p.d33 * r + g[2]) / p.m33]

    q0 = np.array([0.0, 0.0, 0.3, 0.2, -0.05, 0.1])
    sim = Simulator(p, n=1)
    assert sim.backend == "numpy" and "residual" in sim.backend_reason
    sim.reset(q0)
    for _ in range(30):
        sim.step(f)
    ref = solve_ivp(ode, (0, 3.0), q0, rtol=1e-10, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(sim.state[0], ref, atol=1e-5)  # RK4 at 0.1 s: ~2e-6 over 3 s
    plain = Simulator(VesselParams(), n=1)
    plain.reset(q0)
    for _ in range(30):
        plain.step(f)
    assert np.abs(plain.state[0] - ref).max() > 1e-2  # the residual's force is not negligible here


def test_the_nmpc_model_predicts_with_the_same_network():
    """casadi_model_step (the NMPC's and the Kalman filters' prediction) against the simulator, one step."""
    p = VesselParams(residual=random_residual(seed=3, size=1.0), thrust_lag=0.2)
    step = casadi_model_step(0.1, True, residual_hidden(p))
    q0, f = np.array([1.0, 2.0, 0.4, 0.3, 0.1, -0.2]), np.array([1.0, -2.0, 0.5, 1.5])
    a0 = np.array([0.5, 0.0, -0.5, 1.0])
    out = np.asarray(step(np.r_[q0, np.zeros(4), a0], f, np.zeros(3), model_vector(p))).ravel()
    sim = Simulator(p, n=1)
    sim.reset(q0)
    sim._f_act = a0[:, None].copy()  # the delivered thrust at the step's start, as the NMPC's actuator state
    sim.step(f)
    np.testing.assert_allclose(out[:6], sim.state[0], atol=1e-9)
    assert residual_hidden(p, "linear") == 0 and len(model_vector(p, "linear")) < len(model_vector(p))


def _log(tmp_path, name, plant=None, seed=1, duration=300):
    path = tmp_path / f"{name}.parquet"
    args = ["track", "--controller", "excitation:signal=multilevel", "--duration", str(duration), "--field-log",
            "--seed", str(seed), "--out", str(path)] + (["--plant", str(plant)] if plant else [])
    out = runner.invoke(app, args)
    assert out.exit_code == 0, out.output
    return path


def test_identify_learns_the_hull_force_the_model_lacks(tmp_path, monkeypatch):
    log = _log(tmp_path, "hull", HULL, duration=400)
    out = tmp_path / "boat.json"
    res = runner.invoke(app, ["identify", str(log), "--out", str(out), "--residual", "mlp"])
    assert res.exit_code == 0, res.output
    assert "residual model kept" in res.output and "poor held-out fit" not in res.output
    doc = json.loads(out.read_text())
    assert doc["residual"] == "boat.residual.json"
    rec = doc["identification"]["residual"]
    assert rec["status"] == "kept" and rec["heldout_error_with"] < 0.5 * rec["heldout_error_without"]
    # readable from any folder: the vessel file names its residual relative to itself
    monkeypatch.chdir(ROOT)
    params, _ = read_vessel_file(out)
    assert params.residual is not None and params.residual.hidden == 16
    # the model with it has the hull's accelerations (examples/plants/hull.py) within the logged speeds; without
    # it, not (compared as wholes: the fit may split a force between its drag terms and the network)
    rng = np.random.default_rng(0)
    u, v, r = rng.uniform(0.05, 0.3, 300), rng.uniform(-0.1, 0.1, 300), rng.uniform(-0.3, 0.3, 300)
    zero = (np.zeros(300),) * 3
    true_p = VesselParams()
    extra = np.array([-20 * v ** 2, -40 * np.abs(u) * v, -6 * np.abs(u) * r]) / true_p.theta[:3, None]
    truth = np.array(body_rhs((u, v, r), zero, None, true_p, np)) + extra
    with_res = np.array(body_rhs((u, v, r), zero, None, params, np))
    without = np.array(body_rhs((u, v, r), zero, None, replace(params, residual=None), np))
    err_with = np.sqrt(np.mean((with_res - truth) ** 2, axis=1)) / truth.std(axis=1)
    err_without = np.sqrt(np.mean((without - truth) ** 2, axis=1)) / truth.std(axis=1)
    assert np.all(err_with < 0.25), (err_with, err_without)
    assert np.all(err_with < 0.75 * err_without), (err_with, err_without)


def test_identify_does_not_keep_a_residual_the_logs_do_not_need(tmp_path):
    log = _log(tmp_path, "roboat", duration=300)
    out = tmp_path / "boat.json"
    (tmp_path / "boat.residual.json").write_text(random_residual().to_json())  # an earlier run's network
    res = runner.invoke(app, ["identify", str(log), "--out", str(out), "--residual", "mlp"])
    assert res.exit_code == 0, res.output
    assert "residual model not kept" in res.output and "removed" in res.output
    doc = json.loads(out.read_text())
    assert "residual" not in doc and doc["identification"]["residual"]["status"] == "not kept"
    assert not (tmp_path / "boat.residual.json").exists()
    # an unstable network is refused, with a message that says so (a hand-made one: X = 40 tanh(u), a negative
    # surge drag of 40 kg/s against the hull's 6 around rest)
    _, val, *_ = load_pieces([log], 0.2)
    params = read_vessel_file(out)[0]
    push = ResidualModel([1, 1, 1], [1, 1, 1], [[1.0, 0.0, 0.0]], [0.0], [[40.0], [0.0], [0.0]])
    kept, record, note = judge_residual(params, push, val, 100, 15)
    assert kept.residual is None and record["status"] == "refused: unstable"
    assert note.startswith("warning: residual model refused: it makes the model unstable over the held-out horizon (u ")


def test_a_null_residual_is_none_and_a_newer_schema_is_named(tmp_path):
    vessel = {"schema": "asvctl.vessel/1", **VesselParams().to_dict(), "residual": None}
    (tmp_path / "v.json").write_text(json.dumps(vessel))
    assert read_vessel_file(tmp_path / "v.json")[0].residual is None
    doc = json.loads(random_residual().to_json())
    doc["schema"] = "asvctl.residual/9"
    (tmp_path / "r.json").write_text(json.dumps(doc))
    with pytest.raises(VesselFileError, match="has schema asvctl.residual/9; this asvctl reads asvctl.residual/1"):
        read(tmp_path / "r.json")
