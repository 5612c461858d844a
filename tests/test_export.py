"""asvctl export --onnx: the ONNX model computes what the TorchScript policy does and carries its metadata."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from asvctl.controllers.policy import default_policy_path
from asvctl.policyfile import load_policy

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")


def _cli(args, cwd):
    return subprocess.run([sys.executable, "-m", "asvctl", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_the_onnx_model_equals_the_torchscript_policy(tmp_path):
    res = _cli(["export", "default", "--onnx", "--out", "p.onnx"], tmp_path)
    assert res.returncode == 0, res.stderr
    session = ort.InferenceSession(str(tmp_path / "p.onnx"), providers=["CPUExecutionProvider"])
    module, meta = load_policy(default_policy_path())
    obs = np.random.default_rng(5).normal(size=(64, 30)).astype(np.float32)
    got = session.run(None, {"obs": obs})[0]
    with torch.no_grad():
        want = module(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(got, want, atol=6e-5)  # 1e-5 of f_max = 6 N
    props = {p.key: p.value for p in onnx.load(str(tmp_path / "p.onnx")).metadata_props}
    assert json.loads(props["asvctl.json"]) == meta


@pytest.mark.parametrize("args, message", [
    (["export", "default"], "error: say which format to write: --onnx or --pt2 (one of them)"),
    (["export", "default", "--onnx", "--pt2"], "error: say which format to write: --onnx or --pt2 (one of them)"),
    (["export", "none.pt", "--onnx"], "error: policy file none.pt does not exist; pass a file written by `asvctl train`"),
    (["export", "default", "--onnx", "--out", "."], "error: --out . is a folder; give a file name"),
])
def test_bad_exports_are_one_line_and_write_nothing(tmp_path, args, message):
    res = _cli(args, tmp_path)
    assert res.returncode == 2 and res.stderr.strip().startswith(message), res.stderr
    assert not list(tmp_path.glob("*.onnx"))


def test_a_pt2_export_drives_every_command_as_the_torchscript_policy_does(tmp_path):
    """`export --pt2`: a torch.export program with the same metadata; loaded by every command, it tracks as the
    TorchScript policy (the same log), and loading it shows no torch.jit deprecation note."""
    import warnings

    from typer.testing import CliRunner

    from asvctl.cli import app

    res = CliRunner().invoke(app, ["export", "default", "--pt2", "--out", str(tmp_path / "p.pt2")])
    assert res.exit_code == 0 and "torch.export program written to" in res.output, res.output
    program = torch.export.load(str(tmp_path / "p.pt2"), extra_files={"asvctl.json": ""})  # plain torch reads it
    assert isinstance(program, torch.export.ExportedProgram)
    module, meta = load_policy(tmp_path / "p.pt2")
    _, original = load_policy(default_policy_path())
    assert meta == {**original, "format": "torch.export", "exported_from": str(default_policy_path())}
    obs = torch.from_numpy(np.random.default_rng(5).normal(size=(64, 30)).astype(np.float32))
    ts_module, _ = load_policy(default_policy_path())
    with torch.no_grad():
        np.testing.assert_allclose(module(obs).numpy(), ts_module(obs).numpy(), atol=1e-6)
        assert module(obs[0]).shape == (4,)  # one observation, as the controller calls it
    from asvctl.controllers import make_controller
    from asvctl.evaluate import run_tracking
    from asvctl.trajectories import make_trajectory

    logs = [run_tracking(make_controller("drl", policy=str(p)), make_trajectory("sinusoid"), scenario="paper", seed=4,
                         duration=20, estimator="ekf").data for p in (tmp_path / "p.pt2", default_policy_path())]
    np.testing.assert_allclose(logs[0][["x", "y", "f1", "f4"]], logs[1][["x", "y", "f1", "f4"]], atol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        load_policy(default_policy_path())  # asvctl handles TorchScript's deprecation: not shown


def test_a_pt2_export_of_a_residual_hybrid_policy_runs_as_the_torchscript_one(tmp_path):
    """The shipped residual policy through `export --pt2`: hybrid runs the program (through torch: the fast
    network does not read a .pt2) and gives the TorchScript file's commands on the same states (open loop: in
    closed loop the NMPC carries float32 rounding differences of 1e-6 N on)."""
    from asvctl.controllers import ControlContext, make_controller
    from asvctl.controllers.policy import shipped_policy_path
    from asvctl.model import VesselParams
    from typer.testing import CliRunner

    from asvctl.cli import app
    from asvctl.trajectories import make_trajectory

    res = CliRunner().invoke(app, ["export", "hybrid", "--pt2", "--out", str(tmp_path / "h.pt2")])  # a shipped name
    assert res.exit_code == 0 and "hybrid-policy.pt" in res.output, res.output
    traj = make_trajectory("sinusoid")
    ctx = ControlContext(VesselParams(), traj, 0.1, 0, disturbance=lambda: np.zeros(3),
                         forecast=lambda n: np.zeros((3, n)))
    program, script = (make_controller("hybrid", policy=str(p)) for p in (tmp_path / "h.pt2", shipped_policy_path("hybrid")))
    for c in (program, script):
        c.reset(ctx)
    rng = np.random.default_rng(2)
    for k in range(20):
        q = traj(0.1 * k) + rng.normal(0, 0.03, 6)
        np.testing.assert_allclose(program.act(0.1 * k, q), script.act(0.1 * k, q), atol=1e-4)
        program.prepare(), script.prepare()
