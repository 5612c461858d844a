"""The CLI through typer's CliRunner."""

import numpy as np
import pytest
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.logs import ENV, read_log

runner = CliRunner()


@pytest.mark.parametrize("args, message", [
    (["--controller", "lqr"], "error: unknown controller 'lqr'; use one of pid, excitation, nmpc, nmpc-offset-free, drl"),
    (["--trajectory", "spiral"], "error: unknown trajectory 'spiral'; use one of sinusoid, c-curve, line, random-sinusoid"),
    (["--scenario", "storm"], "error: unknown scenario 'storm'; use one of calm, paper or a .json file"),
    (["--duration", "-1"], "error: --duration must be > 0 s, got -1 s"),
    (["--vessel", "nope.json"], "error: vessel file nope.json does not exist"),
])
def test_bad_names_are_rejected(tmp_path, args, message):
    res = runner.invoke(app, ["track", *args, "--out", str(tmp_path / "a.parquet")])
    assert res.exit_code == 2
    assert message in res.output.replace("\n", " ")
    assert not (tmp_path / "a.parquet").exists()


def test_help_on_every_command():
    for cmd in [[], ["track"]]:
        res = runner.invoke(app, [*cmd, "--help"])
        assert res.exit_code == 0 and "Usage" in res.output


def _track(tmp_path, name, seed):
    out = tmp_path / name
    res = runner.invoke(app, ["track", "--scenario", "paper", "--seed", str(seed), "--duration", "10", "--out", str(out)])
    assert res.exit_code == 0, res.output
    return read_log(out)


def test_track_is_seeded(tmp_path):
    a, b, c = _track(tmp_path, "a.parquet", 1), _track(tmp_path, "b.parquet", 1), _track(tmp_path, "c.parquet", 2)
    data_cols = [col for col in a.data.columns if col != "compute_time_s"]
    assert a.data[data_cols].equals(b.data[data_cols])
    assert np.abs(a.data[ENV].to_numpy() - c.data[ENV].to_numpy()).max() > 1e-3
    assert a.meta["seed"] == 1 and a.meta["scenario"]["name"] == "paper"
    for col in ["x_ref", "r_ref", "x_meas", "tau_env_x", "current_v", "compute_time_s"]:
        assert col in a.data


def test_calm_run_carries_zero_disturbance_columns(tmp_path):
    out = tmp_path / "calm.parquet"
    res = runner.invoke(app, ["track", "--duration", "5", "--out", str(out)])
    assert res.exit_code == 0 and "mean error" in res.output
    d = read_log(out).data
    assert (d[ENV].to_numpy() == 0).all() and "x_meas" not in d
