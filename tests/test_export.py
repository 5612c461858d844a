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
    (["export", "default"], "error: say which format to write: --onnx"),
    (["export", "none.pt", "--onnx"], "error: policy file none.pt does not exist; pass a file written by `asvctl train`"),
    (["export", "default", "--onnx", "--out", "."], "error: --out . is a folder; give a file name"),
])
def test_bad_exports_are_one_line_and_write_nothing(tmp_path, args, message):
    res = _cli(args, tmp_path)
    assert res.returncode == 2 and res.stderr.strip().startswith(message), res.stderr
    assert not list(tmp_path.glob("*.onnx"))
