"""The CLI through typer's CliRunner."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from asvctl.cli import app
from asvctl.logs import ENV, read_log

runner = CliRunner()


@pytest.mark.parametrize("args, message", [
    (["--controller", "lqr"], "error: unknown controller 'lqr'; use one of pid, excitation, nmpc, nmpc-offset-free, drl, hybrid "
                              "or package.module:Class"),
    (["--trajectory", "spiral"], "error: unknown trajectory 'spiral'; use one of sinusoid, c-curve, line, random-sinusoid "
                                 "or package.module:Class"),
    (["--scenario", "storm"], "error: unknown scenario 'storm'; use one of calm, paper, river or a .json file"),
    (["--duration", "-1"], "error: --duration must be > 0 s, got -1 s"),
    (["--vessel", "nope.json"], "error: vessel file nope.json does not exist"),
])
def test_bad_names_are_rejected(tmp_path, args, message):
    res = runner.invoke(app, ["track", *args, "--out", str(tmp_path / "a.parquet")])
    assert res.exit_code == 2
    assert message in res.output.replace("\n", " ")
    assert not (tmp_path / "a.parquet").exists()


COMMANDS = ("track", "identify", "train", "compare", "report", "export")


@pytest.mark.parametrize("cmd", COMMANDS)
def test_help_on_every_command_names_its_options_and_keeps_units(cmd):
    res = subprocess.run([sys.executable, "-m", "asvctl", cmd, "--help"], capture_output=True, text=True,
                         env={**os.environ, "COLUMNS": "200"})
    assert res.returncode == 0 and f"Usage: asvctl {cmd}" in res.stdout
    command = typer.main.get_command(app).commands[cmd]
    for param in command.params:  # every option of the command is in its help
        for opt in param.opts:
            if opt.startswith("--"):
                assert opt in res.stdout, opt
    expected_units = {"track": ["[s]", "[default: out/track.parquet]", "[default: pid]"],
                      "identify": ["[m]", "[N]", "[default: 0.45]"], "train": ["[default: 3000]", "[default: ddpg]"],
                      "compare": ["[s]", "[default: 3]"], "report": ["FOLDER"], "export": ["ONNX", "shipped name"]}[cmd]
    for unit in expected_units:
        assert unit in res.stdout, unit


def test_version_alone_and_python_dash_m():
    from asvctl import __version__

    for argv in (["asvctl", "--version"], [sys.executable, "-m", "asvctl", "--version"]):
        exe = argv if argv[0] != "asvctl" else [str(Path(sys.executable).with_name("asvctl")), "--version"]
        res = subprocess.run(exe, capture_output=True, text=True)
        assert res.returncode == 0 and res.stdout.strip() == f"asvctl {__version__}", res.stderr


def test_shell_completion_offers_names_and_choices():
    exe = str(Path(sys.executable).with_name("asvctl"))
    res = subprocess.run([exe], capture_output=True, text=True,
                         env={**os.environ, "_ASVCTL_COMPLETE": "complete_bash",
                              "COMP_WORDS": "asvctl track --controller nm", "COMP_CWORD": "3"})
    assert res.stdout.split() == ["nmpc", "nmpc-offset-free"]
    res = subprocess.run([exe], capture_output=True, text=True,
                         env={**os.environ, "_ASVCTL_COMPLETE": "complete_bash",
                              "COMP_WORDS": "asvctl train --algo ", "COMP_CWORD": "3"})
    assert res.stdout.split() == ["ddpg", "td3", "sac"]  # an Enum: the choices complete


def test_tables_keep_headers_and_units_at_80_columns_when_piped(tmp_path):
    res = subprocess.run([sys.executable, "-m", "asvctl", "compare", "pid", "nmpc", "--repeats", "2", "--duration", "3",
                          "--out", str(tmp_path / "c")], capture_output=True, text=True,
                         env={**os.environ, "COLUMNS": "80"})
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80
    assert "…" not in res.stdout
    for word in ("mean error", "RMSE", "heading", "E_ave", "compute", "median", "p99", "[m]", "[rad]", "[N]", "[ms]"):
        assert word in res.stdout, word
    # k/N progress, one line per run on stderr when piped
    assert [line.split("]")[0] + "]" for line in res.stderr.splitlines()] == ["[1/4]", "[2/4]", "[3/4]", "[4/4]"]
    res = subprocess.run([sys.executable, "-m", "asvctl", "track", "--duration", "3", "--out", str(tmp_path / "t.parquet")],
                         capture_output=True, text=True, env={**os.environ, "COLUMNS": "80"})
    assert "…" not in res.stdout and "[s]" in res.stdout and "[m]" in res.stdout and "[rad]" in res.stdout


def _track(tmp_path, name, seed):
    out = tmp_path / name
    res = runner.invoke(app, ["track", "--scenario", "paper", "--seed", str(seed), "--duration", "10", "--out", str(out)])
    assert res.exit_code == 0, res.output
    return read_log(out)


def test_track_is_seeded(tmp_path):
    a, b, c = _track(tmp_path, "a.parquet", 1), _track(tmp_path, "b.parquet", 1), _track(tmp_path, "c.parquet", 2)
    data_cols = [col for col in a.data.columns if col not in ("compute_time_s", "feedback_time_s")]
    assert a.data[data_cols].equals(b.data[data_cols])
    assert np.abs(a.data[ENV].to_numpy() - c.data[ENV].to_numpy()).max() > 1e-3
    assert a.meta["seed"] == 1 and a.meta["scenario"]["name"] == "paper"
    for col in ["x_ref", "r_ref", "x_meas", "tau_env_x", "current_v", "compute_time_s", "feedback_time_s"]:
        assert col in a.data


def test_calm_run_carries_zero_disturbance_columns(tmp_path):
    out = tmp_path / "calm.parquet"
    res = runner.invoke(app, ["track", "--duration", "5", "--out", str(out)])
    assert res.exit_code == 0 and "mean error" in res.output
    d = read_log(out).data
    assert (d[ENV].to_numpy() == 0).all() and "x_meas" not in d
