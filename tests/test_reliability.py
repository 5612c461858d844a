"""Reliability by class: nothing a user gave or made is lost, every bad input is refused before work starts.

Each class is a table over every command or file kind it applies to, so a new option is covered by
adding a row: bounded integers and nesting depth in every file and option kind; an output that is,
holds, or lies inside an input, for every command that writes; settings of the built-in controllers;
edited compare folders and run folders; SIGTERM handled like Ctrl-C (faults from outside, a real kill).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from asvctl.cli import run

BIG = "1" * 400
VESSEL = {"schema": "asvctl.vessel/1", "m11": 12, "m22": 24, "m33": 1.5, "d11": 6, "d22": 8, "d33": 1.35, "a": 0.45,
          "b": 0.9, "f_max": 6}


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.fixture
def work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "big-vessel.json").write_text(json.dumps(VESSEL).replace('"m11": 12', f'"m11": {BIG}'))
    (tmp_path / "big-scenario.json").write_text('{"wind": {"speed": ' + BIG + "}}")
    (tmp_path / "big-nmpc.json").write_text('{"horizon": ' + BIG + "}")
    (tmp_path / "big-rand.json").write_text('{"scale": {"m11": [1, ' + BIG + "]}}")
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    (tmp_path / "v.json").write_text(json.dumps(VESSEL))
    return tmp_path


def _one_line(code: int, err: str, message: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], err
    assert "Traceback" not in err


O = ["--out", "o.parquet"]
NUMBERS = [  # every file kind and every option kind, a 400-digit integer and 100 000 levels of nesting
    (["track", "--vessel", "big-vessel.json", *O], "an integer of 400 digits (at most 20)"),
    (["track", "--scenario", "big-scenario.json", *O], "an integer of 400 digits (at most 20)"),
    (["track", "--controller", "nmpc", "--nmpc-config", "big-nmpc.json", *O], "an integer of 400 digits"),
    (["train", "--randomize", "big-rand.json", "--out", "r"], "an integer of 400 digits"),
    (["track", "--scenario", "deep.json", *O], "nested too deeply"),
    (["track", "--vessel", "deep.json", *O], "nested too deeply"),
    (["track", "--controller", f"pid:kp={BIG}", *O], "an integer of 400 digits (at most 20)"),
    (["track", "--trajectory", f"line:speed={BIG}", *O], "an integer of 400 digits (at most 20)"),
    (["train", "--reward-weights", '{"k4": ' + BIG + "}", "--out", "r"], "an integer of 400 digits"),
    (["compare", "pid", "--repeats", BIG, "--out", "c"], "--repeats must be a whole number of at most 20 digits"),
    (["track", "--duration", "86400.0000001", *O], "at most 86400 s (one day), got 86400.0000001 s"),
]


@pytest.mark.parametrize("argv, message", NUMBERS, ids=[" ".join(a)[:60] for a, _ in NUMBERS])
def test_numbers_are_bounded_everywhere(work, capsys, argv, message):
    before = _files(work)
    code = run(argv)
    _one_line(code, capsys.readouterr().err, message)
    assert _files(work) == before


SETTINGS = [  # the built-in controllers' settings, checked before any run
    ("pid:kp=[1,2]", "pid setting kp must be three numbers (surge, sway, yaw)"),
    ("pid:i_max=-1", "pid setting i_max must be >= 0, got -1"),
    ('pid:kp={"a":1}', "pid setting kp must be three numbers"),
    ("pid:kv=[1,1,nan]", "pid setting kv must be three numbers (surge, sway, yaw), got '[1,1,nan]'"),
    ("pid:kv=[1,1,1e400]", "pid setting kv must be a finite number, got inf"),
    ("excitation:f_low=0", "excitation setting f_low must be > 0 Hz, got 0 Hz"),
    ("excitation:f_low=0.4,f_high=0.2", "f_high (0.2 Hz) must be above f_low (0.4 Hz)"),
    ("excitation:max_hold=1", "excitation setting max_hold must be at least 5"),
    ("nmpc-offset-free:disturbance_source=magic", "disturbance_source must be own or estimator"),
]


@pytest.mark.parametrize("spec, message", SETTINGS, ids=[s for s, _ in SETTINGS])
def test_controller_settings_are_checked_before_any_run(work, capsys, spec, message):
    code = run(["track", "--controller", spec, *O])
    _one_line(code, capsys.readouterr().err, message)
    assert not Path("o.parquet").exists()


def _make_inputs(root: Path) -> None:
    assert run(["track", "--controller", "excitation", "--duration", "5", "--out", "log.parquet"]) == 0
    (root / "inside").mkdir()
    (root / "inside" / "v.json").write_text(json.dumps(VESSEL))
    from asvctl.controllers.policy import shipped_policy_path

    (root / "inside" / "policy.pt").write_bytes(shipped_policy_path("default").read_bytes())  # a run folder


OUT_IS_INPUT = [  # every command that writes, with an output that is, holds, or lies in one of its inputs
    (["identify", "log.parquet", "--out", "log.parquet"], "is the input LOG log.parquet"),
    (["track", "--vessel", "v.json", "--out", "v.json"], "is the input --vessel v.json"),
    (["track", "--plant", "v.json", "--out", "v.json"], "is the input --plant v.json"),
    (["compare", "pid", "--vessel", "inside/v.json", "--out", "inside", "--force"], "holds the input --vessel"),
    (["compare", "drl", "--policy", "inside", "--out", "inside/c"], "lies inside the input --policy inside"),
    (["train", "--vessel", "inside/v.json", "--out", "inside", "--force"], "holds the input --vessel"),
    (["export", "robust", "--onnx", "--out", str(Path(__file__).parents[1] / "asvctl" / "data" /
                                                  "robust-policy.pt")], "is the input POLICY"),
]


@pytest.mark.parametrize("argv, message", OUT_IS_INPUT, ids=[" ".join(a)[:50] for a, _ in OUT_IS_INPUT])
def test_no_output_ever_overwrites_or_deletes_an_input(work, capsys, argv, message):
    _make_inputs(work)
    capsys.readouterr()
    before = {p: p.read_bytes() for p in work.rglob("*") if p.is_file()}
    code = run(argv)
    _one_line(code, capsys.readouterr().err, message)
    assert {p: p.read_bytes() for p in work.rglob("*") if p.is_file()} == before


def test_an_output_given_as_a_symlink_writes_its_target(work):
    (work / "link.parquet").symlink_to(work / "target.parquet")
    assert run(["track", "--duration", "2", "--out", "link.parquet"]) == 0
    assert (work / "link.parquet").is_symlink() and (work / "target.parquet").is_file()


def test_force_replaces_a_run_only_after_every_setting_is_checked(work, capsys):
    assert run(["train", "--episodes", "2", "--eval-every", "2", "--out", "r"]) == 0
    before = _files(work / "r")
    capsys.readouterr()
    code = run(["train", "--episodes", "2", "--out", "r", "--force", "--select", "vs:pid:kp=abc"])
    _one_line(code, capsys.readouterr().err, "pid setting kp must be three numbers")
    assert _files(work / "r") == before


def test_report_refuses_an_edited_log_and_a_resume_refuses_an_edited_config(work, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq

    assert run(["compare", "pid", "--repeats", "2", "--duration", "3", "--out", "c"]) == 0
    log = work / "c" / "pid-sinusoid-1.parquet"
    table = pq.read_table(log)
    d = table.to_pandas()
    d["f1"] *= 3  # thrusts tripled, metadata kept
    pq.write_table(pa.Table.from_pandas(d, preserve_index=False).replace_schema_metadata(table.schema.metadata), log)
    capsys.readouterr()
    _one_line(run(["report", "c"]), capsys.readouterr().err, "was changed after the compare wrote it")
    assert not (work / "c" / "report.html").exists()

    assert run(["train", "--episodes", "2", "--eval-every", "2", "--out", "r"]) == 0
    cfg = json.loads((work / "r" / "config.json").read_text())
    (work / "r" / "config.json").write_text(json.dumps({**cfg, "net": [8, 8]}))
    capsys.readouterr()
    _one_line(run(["train", "--resume", "r", "--episodes", "1"]), capsys.readouterr().err,
              "config.json says net = (8, 8) but the checkpoint was trained with (300, 300)")
    (work / "r" / "config.json").write_text(json.dumps(cfg))
    for name, garbage in (("rng_state.pkl", b"garbage"), ("replay.npz", b"garbage"), ("model_last.zip", b"x")):
        keep = (work / "r" / name).read_bytes()
        (work / "r" / name).write_bytes(garbage)
        capsys.readouterr()
        _one_line(run(["train", "--resume", "r", "--episodes", "1"]), capsys.readouterr().err,
                  f"the checkpoint's {name} is damaged")
        (work / "r" / name).write_bytes(keep)


CLI = [sys.executable, "-m", "asvctl"]


def _wait_for(pattern: str, root: Path, timeout: float = 120) -> None:
    deadline = time.time() + timeout
    while not list(root.glob(pattern)):
        assert time.time() < deadline, f"{pattern} never appeared"
        time.sleep(0.05)


def test_sigterm_during_compare_keeps_the_finished_repeats_and_leaves_no_lock(tmp_path):
    out = tmp_path / "cmp"
    proc = subprocess.Popen([*CLI, "compare", "pid", "--duration", "3", "--repeats", "1000", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _wait_for(".cmp.partial-*/pid-sinusoid-2.parquet", tmp_path)
    proc.send_signal(signal.SIGTERM)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, text  # the finished repeats kept; the exit code says it did not finish
    from asvctl.folders import load_compare

    settings, _, logs = load_compare(out)
    assert settings["interrupted"] is True and len(logs) == settings["repeats"] >= 2
    assert not list(tmp_path.glob(".cmp.*"))  # no staging folder, no lock


def _train_to_a_checkpoint(tmp_path, tiny_train):
    """A long ``asvctl train`` into ``tmp_path/r``, running, once it has written its first checkpoint."""
    proc = subprocess.Popen([*CLI, "train", *tiny_train, "--episodes", "100000", "--eval-every", "2",
                             "--out", str(tmp_path / "r")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _wait_for("r/checkpoint.json", tmp_path)
    return proc, tmp_path / "r"


def test_sigterm_during_train_checkpoints_and_leaves_no_lock(tmp_path, tiny_train):
    proc, run_dir = _train_to_a_checkpoint(tmp_path, tiny_train)
    proc.send_signal(signal.SIGTERM)
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, text
    assert "interrupted, checkpoint saved" in " ".join(text.split())
    assert (run_dir / "policy_last.pt").is_file() and not list(tmp_path.glob(".r.lock"))


def test_a_second_ctrl_c_while_the_run_is_saved_is_held_until_it_is_saved(tmp_path, tiny_train):
    """Two SIGINTs 50 ms apart (an impatient user): the first stops training, the second lands while the last
    checkpoint and policies are written and is held until they are; the run says how to continue."""
    import pandas as pd

    proc, run_dir = _train_to_a_checkpoint(tmp_path, tiny_train)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, text
    assert "interrupted, checkpoint saved" in " ".join(text.split()) and "Traceback" not in text
    assert (run_dir / "policy_last.pt").is_file() and (run_dir / "policy.pt").is_file()
    done = json.loads((run_dir / "checkpoint.json").read_text())["episodes"]
    assert len(pd.read_parquet(run_dir / "learning_curve.parquet")) == done  # the last checkpoint is the run's end


LATE = [  # what used to be found only after work had started (or never): refused first
    (["track", "--trajectory", "c-curve:speed=0.0001", *O], "implies a 9.42e+04 s run (its default duration)"),
    (["track", "--trajectory", "line:speed=1e-200", *O], "speed must be in [0.0001, 100] m/s, got 1e-200"),
    (["compare", "pid", "-t", "c-curve:speed=0.0001", "--out", "c"], "implies a 9.42e+04 s run"),
    (["sweep", "train", "--seeds", "0-999999999", "--out", "sw"], "names 1000000000 runs; a sweep has at most 10000"),
]


@pytest.mark.parametrize("argv, message", LATE, ids=[" ".join(a)[:50] for a in [x for x, _ in LATE]])
def test_derived_quantities_are_checked_before_any_work(work, capsys, argv, message):
    before = _files(work)
    _one_line(run(argv), capsys.readouterr().err, message)
    assert _files(work) == before


def test_a_randomisation_the_vessel_cannot_have_is_refused_before_force_deletes(work, capsys):
    (work / "rand.json").write_text(json.dumps({"set": {"dead_band": [0.0, 5.0]}}))  # > this vessel's f_max 3 N
    (work / "small.json").write_text(json.dumps({**VESSEL, "f_max": 3}))
    assert run(["train", "--episodes", "2", "--eval-every", "2", "--out", "r"]) == 0
    before = _files(work / "r")
    capsys.readouterr()
    code = run(["train", "--episodes", "2", "--vessel", "small.json", "--randomize", "rand.json", "--out", "r",
                "--force"])
    _one_line(code, capsys.readouterr().err, "dead_band must be in [0, 3] N, got 5.0 (a corner of the randomisation")
    assert _files(work / "r") == before


def test_report_checks_every_folder_before_it_writes_any(work, capsys):
    for name in ("a", "b"):
        assert run(["compare", "pid", "--repeats", "1", "--duration", "2", "--out", f"out/{name}"]) == 0
    (work / "out" / "b" / "summary.parquet").write_bytes(b"broken")
    capsys.readouterr()
    _one_line(run(["report", "out"]), capsys.readouterr().err, "summary.parquet was changed after the compare wrote it")
    assert not (work / "out" / "a" / "report.html").exists()


def test_messages_name_the_right_thing(work, capsys):
    """A diverging run is one line naming the step and the likely causes; a setting's own name, not --seed."""
    (work / "tiny.json").write_text(json.dumps({**VESSEL, "m11": 1e-6}))
    _one_line(run(["track", "--plant", "tiny.json", "--duration", "10", *O]), capsys.readouterr().err,
              "the simulation diverged at t = 0.3 s (step 3)")
    assert not Path("o.parquet").exists()
    _one_line(run(["track", "--trajectory", "random-sinusoid:seed=-1", *O]), capsys.readouterr().err,
              "random-sinusoid setting seed must be at least 0, got -1")


PLUGINS = '''
import numpy as np

from asvctl.controllers import Controller
from asvctl.effects import PlantEffect
from asvctl.estimators import Estimator


class Boom(Estimator):
    name = "boom"

    def reset(self, model, dt, z0):
        return np.asarray(z0, float)

    def update(self, z, f):
        raise RuntimeError("boom in update")


class Short(Estimator):
    name = "short"

    def reset(self, model, dt, z0):
        return np.zeros(3)

    def update(self, z, f):
        return np.zeros(3)


class Broken(Estimator):
    def __init__(self):
        raise KeyError("x")


class ThreeThrusts(Controller):
    name = "three"

    def act(self, t, q):
        return np.zeros(3)


class BadForce(PlantEffect):
    name = "bad-force"

    def force(self, q, f):
        return np.zeros(2)
'''

PLUGIN_CASES = [  # a user's plug-in that raises or returns the wrong shape: its fault, one line, exit 2
    (["track", "--estimator", "p/plug.py:Boom", *O], "the estimator 'plug.py:Boom' raised RuntimeError: boom in update (in "
                                                      "update, plug.py line"),
    (["track", "--estimator", "p/plug.py:Short", *O], "the estimator 'plug.py:Short' returned shape (3,), not the 6 states"),
    (["track", "--estimator", "p/plug.py:Broken", *O], "estimator 'p/plug.py:Broken' failed to build: KeyError"),
    (["track", "--estimator", "p/syntax.py:X", *O], "does not compile (SyntaxError at line 1"),
    (["track", "--controller", "p/plug.py:ThreeThrusts", *O], "the controller 'plug.py:ThreeThrusts' returned shape (3,), not the 4"),
    (["track", "--plant", "badforce.json", *O], "plant effect 'plug.py:BadForce': force returned shape (2,), not (3, 1)"),
    (["train", "--estimator", "p/plug.py:Boom", "--episodes", "2", "--out", "r"], "the estimator 'plug.py:Boom' raised"),
    (["track", "--estimator", "p/plug.py:Boom", "--out", "p/plug.py"], "is the input plug-in file p/plug.py"),
    (["compare", "pid", "--estimator", "p/plug.py:Short", "--out", "p", "--force"], "holds the input plug-in file"),
    (["track", "--plant", "badforce.json", "--out", "p/plug.py"], "is the input plug-in file p/plug.py"),
    (["compare", "pid", "--out", "."], "is the folder you are working in (or holds it)"),
    (["identify", "log.parquet", "log.parquet", "--out", "v2.json"], "log log.parquet is given twice"),
]


@pytest.mark.parametrize("argv, message", PLUGIN_CASES, ids=[" ".join(a)[:50] for a, _ in PLUGIN_CASES])
def test_a_users_plug_in_fault_is_one_line_and_leaves_nothing(work, capsys, argv, message):
    (work / "p").mkdir()
    (work / "p" / "plug.py").write_text(PLUGINS)
    (work / "p" / "syntax.py").write_text("def broken(:\n")
    (work / "badforce.json").write_text(json.dumps({**VESSEL, "effects": ["p/plug.py:BadForce"]}))
    assert run(["track", "--controller", "excitation", "--duration", "5", "--out", "log.parquet"]) == 0
    capsys.readouterr()
    before = {p: p.read_bytes() for p in work.rglob("*") if p.is_file()}
    _one_line(run(argv), capsys.readouterr().err, message)
    assert {p: p.read_bytes() for p in work.rglob("*") if p.is_file()} == before
    assert not (work / "r").exists()  # no half-made run folder to block the next try


SECOND_TRIAL = [  # found by a second new-user trial: each destroyed something or ended in exit 1
    (["track", "--duration", "1", "--out", "/dev/null"], "--out /dev/null is not a regular file"),
    (["export", "", "--onnx"], "an empty argument ('') on the command line"),
    (["train", "--reward-weights", '{"k4":1,"k4":2}', "--out", "r"], "the key 'k4' is given twice"),
    (["train", "--max-steps", "99999999999999999999999", "--out", "r"], "at most 20 digits"),
    (["train", "--obs-noise", "1e308", "--out", "r"], "--obs-noise must be <= 10, got 1e+308"),
    (["track", "--estimator", "p/more.py:Nothing", *O], "the estimator 'more.py:Nothing' returned NoneType"),
    (["track", "--estimator", "p/more.py:Leaves", *O], "the estimator 'more.py:Leaves' raised SystemExit(3)"),
]


@pytest.mark.parametrize("argv, message", SECOND_TRIAL, ids=[" ".join(a)[:50] for a, _ in SECOND_TRIAL])
def test_second_trial_cases(work, capsys, argv, message):
    (work / "p").mkdir()
    (work / "p" / "more.py").write_text(
        "import sys\nimport numpy as np\nfrom asvctl.estimators import Estimator\n\n\n"
        "class Nothing(Estimator):\n    name = 'nothing'\n\n    def reset(self, model, dt, z0):\n"
        "        return None\n\n    def update(self, z, f):\n        return None\n\n\n"
        "class Leaves(Estimator):\n    name = 'leaves'\n\n    def reset(self, model, dt, z0):\n"
        "        return np.asarray(z0, float)\n\n    def update(self, z, f):\n        sys.exit(3)\n")
    before = _files(work)
    _one_line(run(argv), capsys.readouterr().err, message)
    assert _files(work) == before


NOT_FILES = [  # an input that is a FIFO, or an empty word that pathlib would read as the working folder
    (["identify", "fifo.parquet", "--out", "v.json"], "log file fifo.parquet is a FIFO, not a file"),
    (["track", "--vessel", "fifo.json", *O], "vessel file fifo.json is a FIFO, not a file"),
    (["track", "--policy", "fifo.pt", "--controller", "drl", *O], "policy file fifo.pt is a FIFO, not a file"),
    (["track", "--vessel", "", *O], "--vessel got an empty value; give a value or leave the option out"),
    (["track", "--out="], "--out got an empty value; give a value or leave the option out"),
    (["identify", ""], "an empty argument ('') on the command line; give a file name or leave it out"),
    (["compare", "pid", "-o", ""], "-o got an empty value"),
]


@pytest.mark.parametrize("argv, message", NOT_FILES, ids=[" ".join(a)[:50] for a, _ in NOT_FILES])
def test_a_fifo_or_an_empty_word_is_named_for_what_it_is(work, capsys, argv, message):
    for name in ("fifo.parquet", "fifo.json", "fifo.pt"):
        os.mkfifo(work / name)
    before = _files(work)
    _one_line(run(argv), capsys.readouterr().err, message)
    assert _files(work) == before


@pytest.mark.parametrize("name, edit", [
    ("summary.csv", lambda t: t.replace("pid,", "nmpc,", 1)),
    ("settings.json", lambda t: t.replace('"seed": 0', '"seed": 7')),
    ("settings.json", lambda t: t.replace('"criterion": "mean_error"', '"criterion": "mean_thrust"')),
    ("differences.csv", lambda t: t + "\n"),
])
def test_report_refuses_an_edited_summary_or_settings(work, capsys, name, edit):
    assert run(["compare", "pid", "pid:kp=[1,1,2]", "--repeats", "2", "--duration", "2", "--out", "c"]) == 0
    path = work / "c" / name
    text = path.read_text()
    assert edit(text) != text
    path.write_text(edit(text))
    capsys.readouterr()
    _one_line(run(["report", "c"]), capsys.readouterr().err, f"{name} was changed after the compare wrote it")
    (work / "c" / "sha256.json").unlink()  # and with the checksums removed as well
    _one_line(run(["report", "c"]), capsys.readouterr().err, "sha256.json is missing")


@pytest.mark.parametrize("name, edit, message", [
    ("differences.csv", lambda t: t.replace(t.split("\n")[1].split(",")[3], "-0.5", 1), "differences.csv disagrees"),
    ("summary.csv", lambda t: t.replace(t.split("\n")[1].split(",")[4], "0.01", 1), "summary.csv disagrees"),
])
def test_report_refuses_an_edit_even_with_its_checksum_updated(work, capsys, name, edit, message):
    from asvctl.folders import file_sha256

    assert run(["compare", "pid", "pid:kp=[1,1,2]", "--repeats", "2", "--duration", "2", "--out", "c"]) == 0
    path = work / "c" / name
    path.write_text(edit(path.read_text()))
    sums = json.loads((work / "c" / "sha256.json").read_text())
    sums[name] = file_sha256(path)  # the forger updates the checksum too
    (work / "c" / "sha256.json").write_text(json.dumps(sums))
    capsys.readouterr()
    _one_line(run(["report", "c"]), capsys.readouterr().err, message)
    assert not (work / "c" / "report.html").exists()


def test_report_never_writes_through_a_symlink_and_force_keeps_a_complete_folder(work, capsys):
    assert run(["compare", "pid", "--repeats", "1", "--duration", "2", "--out", "c"]) == 0
    log = work / "c" / "pid-sinusoid-0.parquet"
    keep = log.read_bytes()
    (work / "c" / "report.md").symlink_to(log)
    capsys.readouterr()
    _one_line(run(["report", "c"]), capsys.readouterr().err, "report.md is a symlink")
    assert log.read_bytes() == keep


def test_an_interrupted_compare_with_force_keeps_the_complete_old_folder(tmp_path):
    out = tmp_path / "cmp"
    assert subprocess.run([*CLI, "compare", "pid", "--duration", "3", "--repeats", "2", "--out", str(out)],
                          capture_output=True).returncode == 0
    old = json.loads((out / "settings.json").read_text())
    proc = subprocess.Popen([*CLI, "compare", "pid", "--duration", "3", "--repeats", "1000", "--out", str(out),
                             "--force"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _wait_for(".cmp.partial-*/pid-sinusoid-2.parquet", tmp_path)
    proc.send_signal(signal.SIGTERM)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "--force replaces a folder only with a complete compare" in " ".join(text.split())
    assert json.loads((out / "settings.json").read_text()) == old
    assert not list(tmp_path.glob(".cmp.*"))


def test_a_jittered_clock_is_named_not_called_too_little_data(work, capsys):
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    assert run(["track", "--controller", "excitation", "--duration", "60", "--out", "exc.parquet"]) == 0
    table = pq.read_table("exc.parquet")
    df = table.to_pandas()
    df["t"] = np.sort(df["t"].to_numpy() + np.random.default_rng(0).uniform(-0.04, 0.04, len(df)))
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata(table.schema.metadata),
                   "jit.parquet")
    capsys.readouterr()
    _one_line(run(["identify", "jit.parquet", "--out", "id.json"]), capsys.readouterr().err,
              "jit.parquet: its time column t is irregular (")
    assert not (work / "id.json").exists()
    gaps = df.copy()  # a few dropouts are segments, not an irregular clock
    gaps["t"] = np.arange(len(df)) * 0.1 + np.where(np.arange(len(df)) >= 300, 2.0, 0.0)
    pq.write_table(pa.Table.from_pandas(gaps, preserve_index=False).replace_schema_metadata(table.schema.metadata),
                   "gap.parquet")
    assert run(["identify", "gap.parquet", "--out", "id.json"]) == 0
