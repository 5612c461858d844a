"""Bad input, systematically: every command and option kind ends in exit 2 and one line, and writes nothing.

The table covers numbers (zero, tiny, NaN, inf, huge, negative, not a number), seeds,
paths (a folder, a path under a regular file, a missing file, an unwritable place) and
files (wrong JSON, wrong schema, wrong types). The property-based tests feed the numeric
options and the file readers random values, random bytes and truncated files: whatever
the input, the exit code is 0 or 2 and no traceback reaches stderr.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from asvctl.cli import run


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A folder holding one bad input of each kind; the CLI runs inside it."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("not json, not parquet\n")
    (tmp_path / "vessel-as-scenario.json").write_text(json.dumps({"schema": "asvctl.vessel/1", "m11": 12}))
    (tmp_path / "w0.json").write_text(json.dumps({"waves": {"force_std": 0.3, "w0": 0}}))
    (tmp_path / "noise-inf.json").write_text('{"noise_std": Infinity}')
    (tmp_path / "nmpc-str.json").write_text(json.dumps({"q_pos": "a"}))
    (tmp_path / "nmpc-neg.json").write_text(json.dumps({"r_rate": -1}))
    (tmp_path / "nmpc-list.json").write_text("[1, 2]")
    (tmp_path / "vessel-reverse.json").write_text(json.dumps({"schema": "asvctl.vessel/1", "m11": 12, "m22": 24,
                                                              "m33": 1.5, "d11": 6, "d22": 8, "d33": 1.35, "a": 0.45,
                                                              "b": 0.9, "f_max": 6, "reverse_efficiency": 0.7}))
    (tmp_path / "vessel-neg.json").write_text(json.dumps({"schema": "asvctl.vessel/1", "m11": -1, "m22": 24,
                                                          "m33": 1.5, "d11": 6, "d22": 8, "d33": 1.35, "a": 0.45,
                                                          "b": 0.9, "f_max": 6}))
    return tmp_path


O = ["--out", "o.parquet"]
C = ["--out", "cmp"]
CASES = [
    # numbers
    (["track", "--duration", "0", *O], "--duration must be > 0 s, got 0 s"),
    (["track", "--duration", "0.01", *O], "--duration must be at least one control step (0.1 s), got 0.01 s"),
    (["track", "--duration", "nan", *O], "--duration must be a finite number, got nan"),
    (["track", "--duration", "inf", *O], "--duration must be a finite number, got inf"),
    (["track", "--duration", "1e9", *O], "--duration must be at most 86400 s (one day), got 1000000000 s"),
    (["track", "--duration", "-3", *O], "--duration must be > 0 s, got -3 s"),
    (["track", "--duration", "abc", *O], "Invalid value for '--duration'"),
    (["track", "--seed", "-1", *O], "--seed must be at least 0, got -1"),
    (["track", "--seed", "4294967296", *O], "--seed must be at most 4294967295, got 4294967296"),
    (["track", "--seed", "1.5", *O], "Invalid value for '--seed'"),
    (["track", "--controller", "nmpc", "--horizon", "1", *O], "NMPC horizon must be at least 2 steps, got 1"),
    (["track", "--controller", "nmpc", "--horizon", "100000", *O], "NMPC horizon must be at most 400 steps"),
    (["track", "--controller", "nmpc:allocation=lp", *O], "NMPC setting allocation must be plan or least, got 'lp'"),
    (["track", "--controller", "nmpc:allocation=1", *O], "NMPC setting allocation must be plan or least, got 1"),
    (["track", "--controller", "nmpc:solver=1", *O], "NMPC setting solver must be one of rti, sqp-rti, fatrop, ipopt"),
    (["track", "--controller", "nmpc:allocation=least", "--vessel", "vessel-reverse.json", *O],
     "allocation=least needs linear thrusters"),
    (["track", "--nope", *O], "No such option: --nope"),
    (["train", "--episodes", "0"], "--episodes must be at least 1, got 0"),
    (["train", "--eval-every", "0"], "--eval-every must be at least 1, got 0"),
    (["train", "--threads", "0"], "--threads must be at least 1, got 0"),
    (["train", "--batch-size", "0"], "--batch-size must be at least 1, got 0"),
    (["train", "--train-freq", "0"], "--train-freq must be at least 1, got 0"),
    (["train", "--gradient-steps", "-2"], "--gradient-steps must be at least 1, got -2"),
    (["train", "--seed", "-1"], "--seed must be at least 0, got -1"),
    (["train", "--obs-noise", "nan"], "--obs-noise must be a finite number, got nan"),
    (["train", "--obs-noise", "-0.1"], "--obs-noise must be >= 0, got -0.1"),
    (["compare", "pid", "--repeats", "0", *C], "--repeats must be at least 1, got 0"),
    (["compare", "pid", "--duration", "0", *C], "--duration must be > 0 s, got 0 s"),
    (["compare", "pid", "--duration", "inf", *C], "--duration must be a finite number, got inf"),
    (["compare", "pid", "--seed", "-5", *C], "--seed must be at least 0, got -5"),
    (["train", "--time-budget", "0"], "--time-budget must be > 0 min, got 0 min"),
    (["train", "--time-budget", "nan"], "--time-budget must be a finite number, got nan"),
    (["train", "--max-steps", "0"], "--max-steps must be at least 1, got 0"),
    (["train", "--energy-norm", "l3"], "Invalid value for '--energy-norm'"),
    (["track", "--controller", ":x", *O], "':x' is not module:Name"),
    (["track", "--controller", ".a:x", *O], "cannot import .a for controller '.a:x'"),
    (["train", "--select", "best"], "--select must be 'error' or 'vs:CONTROLLER' (e.g. vs:nmpc), got 'best'"),
    (["train", "--select", "vs:"], "--select must be 'error' or 'vs:CONTROLLER' (e.g. vs:nmpc), got 'vs:'"),
    (["train", "--select", "vs:drl"], "--select vs:drl would need a policy file; name a model-based baseline"),
    (["train", "--select", "vs:nope"], "--select vs:nope: unknown controller 'nope'; use one of pid,"),
    (["compare", "drl:action_filter=1", *C], "drl setting action_filter must be < 1, got 1"),
    (["track", "--controller", "drl:action_filter=-0.5", *O], "drl setting action_filter must be >= 0, got -0.5"),
    (["train", "--randomize", "identified:0"], "--randomize 'identified:0': K must be a positive number"),
    (["train", "--randomize", "identified:2"], "--randomize identified:K needs --vessel FILE written by"),
    (["train", "--randomize", "nofile.json"], "randomisation spec nofile.json"),
    (["identify", "--max-delay", "-1", "afile"], "--max-delay must be at least 0, got -1"),
    (["identify", "--model", "cubic", "afile"], "Invalid value for '--model'"),
    (["identify", "--residual", "gp", "afile"], "Invalid value for '--residual'"),
    (["identify", "--a", "nan", "afile"], "--a must be a finite number, got nan"),
    (["identify", "--b", "0", "afile"], "--b must be > 0, got 0"),
    (["identify", "--f-max", "-1", "afile"], "--f-max must be > 0, got -1"),
    (["identify", "--validation-fraction", "2", "afile"], "--validation-fraction must be in (0, 0.9), got 2: the "
     "delay, lag and drag model are chosen by how well they predict the held-out end of each file"),
    (["identify", "--validation-fraction", "0", "afile"], "--validation-fraction must be in (0, 0.9), got 0"),
    # paths
    (["track", "--out", "adir"], "--out adir is a folder; give a file name"),
    (["track", "--out", "afile/x.parquet"], "--out afile/x.parquet: afile is a file, not a folder"),
    (["track", "--out", "/proc/asvctl/x.parquet"], "cannot write into /proc"),
    (["identify", "--out", "adir", "afile"], "--out adir is a folder"),
    (["compare", "pid", "--out", "afile"], "--out afile is a file; give a folder"),
    (["compare", "pid", "--out", "afile/x"], "--out afile/x: afile is a file, not a folder"),
    (["train", "--out", "afile"], "--out afile is a file; give a folder"),
    (["train", "--resume", "adir"], "--resume adir: not a resumable run folder (missing config.json"),
    (["report", "nope"], "nope does not exist"),
    (["report", "afile"], "afile is not a folder"),
    (["report", "adir"], "adir holds no compare folder"),
    (["identify", "adir"], "log file adir is a folder; pass the Parquet files in it"),
    (["identify", "missing.parquet"], "log file missing.parquet does not exist"),
    (["track", "--vessel", "adir", *O], "vessel file adir is a folder"),
    (["track", "--vessel", "missing.json", *O], "vessel file missing.json does not exist"),
    (["track", "--controller", "drl", "--policy", "adir", *O], "policy file adir is a folder"),
    (["track", "--policy", "afile", *O], "--policy applies to a controller with a policy setting (drl, hybrid), not 'pid'"),
    (["compare", "pid", "--policy", "afile", *C], "--policy applies to a controller with a policy setting (drl, hybrid); add one"),
    (["track", "--controller", "drl:policy=robust", "--policy", "default", *O], "drl:policy=robust sets policy itself; drop --policy"),
    (["track", "--controller", "hybrid:policy=missing.pt,blend=0.2", *O], "policy file missing.pt does not exist"),
    (["track", "--controller", "hybrid:policy=adir", *O], "policy file adir is a folder"),
    (["track", "--controller", "hybrid:policy=1", *O], "hybrid setting policy must be a policy file or a shipped name"),
    (["track", "--controller", "drl:policy=1", *O], "drl setting policy must be a policy file or a shipped name"),
    (["track", "--controller", "hybrid:base=", *O], "hybrid setting base must name a controller spec"),
    (["track", "--controller", "hybrid:base=1", *O], "hybrid setting base must name a controller spec"),
    (["track", "--controller", "hybrid:base=hybrid", *O], "hybrid setting base cannot be hybrid"),
    (["track", "--controller", "hybrid:policy=hybrid,base=hybrid", *O], "hybrid setting base cannot be hybrid"),
    (["track", "--estimator", "ekf:wave_freq=40", *O], "estimator setting wave_freq 40 rad/s is at or above"),
    (["track", "--estimator", "ekf:wave_freq=-1", *O], "estimator setting wave_freq must be"),
    (["track", "--estimator", "ukf:wave_freq=nan", *O], "estimator setting wave_freq must be"),
    (["track", "--estimator", "ekf:wave_std=0.5", *O],
     "estimator setting wave_std shapes the wave oscillator, which is off without wave_freq; set wave_freq too"),
    (["track", "--estimator", "none:wave_freq=0.8", *O], "estimator 'none' takes no settings, got wave_freq; drop them"),
    (["track", "--controller", "nmpc:disturbance_source=estimator", "--estimator", "ekf", *O],
     "disturbance_source=estimator needs the offset-free NMPC"),
    (["track", "--estimator", "ekf:wave_damping=-0.1", *O], "estimator setting wave_damping must be"),
    (["track", "--controller", "hybrid:policy=hybrid,blend=0.3", *O], "hybrid setting blend applies to a plain policy"),
    (["track", "--controller", "hybrid:blend=1.5", *O], "hybrid setting blend must be"),
    (["track", "--controller", "hybrid:blend=nan", *O], "hybrid setting blend must be"),
    (["track", "--controller", "hybrid:blend_high=1.5", *O], "hybrid setting blend_high must be <= 1, got 1.5"),
    (["track", "--controller", "hybrid:gate=wide", *O], "hybrid setting gate must be a number or auto, got 'wide'"),
    (["track", "--controller", "hybrid:blend_high=most", *O],
     "hybrid setting blend_high must be a number, auto or null, got 'most'"),
    (["track", "--controller", "hybrid:blend_high=0.3,wander_low=-1", *O], "hybrid setting wander_low must be >= 0"),
    (["track", "--controller", "hybrid:blend_high=0.3,wander_low=0.9,wander_high=0.5", *O],
     "hybrid settings wander_low and wander_high must satisfy 0 <= wander_low < wander_high, got 0.9 and 0.5"),
    (["track", "--controller", "hybrid:blend_high=0.3,wander_low=0.9", *O],
     "got 0.9 and 0.8829 (wander_high is its default; give both)"),
    (["track", "--controller", "hybrid:policy=hybrid,blend_high=0.3", *O],
     "hybrid setting blend_high applies to a plain policy"),
    (["track", "--controller", "hybrid:policy=hybrid,policy_input=estimate", *O],
     "hybrid setting policy_input applies to a plain policy"),
    (["track", "--controller", "hybrid:policy=hybrid,wander_low=0.5", *O],
     "hybrid setting wander_low applies to a plain policy"),
    (["track", "--controller", "hybrid:blend_high=null,wander_low=0.5", *O],
     "hybrid settings wander_low and wander_high shape the share's schedule, which blend_high=null turns off"),
    (["track", "--controller", "hybrid:policy_input=raw", *O],
     "hybrid setting policy_input must be one of trained, estimate, measurement, got 'raw'"),
    (["track", "--controller", "hybrid:blend_high=0.3", *O],
     "hybrid setting blend_high needs the estimator's disturbance estimate; run with --estimator ekf"),
    (["track", "--controller", "hybrid:wander_low=0.5", *O],
     "hybrid setting wander_low needs the estimator's disturbance estimate; run with --estimator ekf"),
    # files
    (["identify", "afile"], "afile is not a readable Parquet file"),
    (["track", "--vessel", "afile", *O], "vessel file afile is not valid JSON"),
    (["track", "--vessel", "vessel-neg.json", *O], "vessel parameter m11 must be a positive finite number, got -1.0"),
    (["track", "--scenario", "vessel-as-scenario.json", *O], "schema 'asvctl.vessel/1' is not asvctl.scenario/1"),
    (["track", "--scenario", "w0.json", *O], "waves.w0 (the modal frequency) must be > 0 rad/s"),
    (["track", "--scenario", "noise-inf.json", *O], "Infinity is not a JSON number"),
    (["track", "--controller", "nmpc", "--nmpc-config", "nmpc-str.json", *O], "NMPC setting q_pos must be a number, got 'a'"),
    (["track", "--controller", "nmpc", "--nmpc-config", "nmpc-neg.json", *O], "NMPC setting r_rate must be >= 0, got -1"),
    (["track", "--controller", "nmpc", "--nmpc-config", "nmpc-list.json", *O], "must be a JSON object of settings"),
    (["track", "--controller", "drl", "--policy", "afile", *O], "afile is not a TorchScript or torch.export policy"),
]


@pytest.mark.parametrize("argv, message", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_leaves_nothing(work, capsys, argv, message):
    before = _files(work)
    code = run(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and message in lines[0], lines[0]
    assert "Traceback" not in err
    assert _files(work) == before


def test_a_policy_with_the_wrong_output_size_is_refused(work, capsys):
    import torch

    from asvctl.controllers.policy import default_policy_path
    from asvctl.policyfile import load_policy

    _, meta = load_policy(default_policy_path())

    class Three(torch.nn.Module):
        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return obs[..., :3]

    torch.jit.save(torch.jit.script(Three()), "three.pt", _extra_files={"asvctl.json": json.dumps(meta)})
    code = run(["track", "--controller", "drl", "--policy", "three.pt", "--out", "o.parquet"])
    err = capsys.readouterr().err
    assert code == 2 and "the network outputs shape (3,), not the 4 thrusts" in err, err
    assert not Path("o.parquet").exists()


# ---------------------------------------------------------------------------
# property-based: whatever the value or the bytes, exit 0 or 2 and no traceback
# ---------------------------------------------------------------------------

PROPERTY = settings(max_examples=25, deadline=None,  # a loaded CI machine: no timing health checks
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                           HealthCheck.filter_too_much])
NUMBER_TEXT = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers().map(str),
                        st.text(max_size=8))


def _assert_clean(code: int, err: str) -> None:
    assert code in (0, 2), err
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err


def _cheap_duration(text: str) -> bool:
    """Valid durations beyond 2 s would only make the test slow, not test more of the validation."""
    try:
        return not 2.0 < float(text) <= 86400.0
    except ValueError:
        return True


@PROPERTY
@given(duration=NUMBER_TEXT, seed=st.one_of(st.integers(-2 ** 40, 2 ** 40).map(str), st.text(max_size=6)))
def test_track_numeric_options(work, capsys, duration, seed):
    assume(_cheap_duration(duration) and not duration.startswith("-") and not seed.startswith("-"))
    code = run(["track", "--duration", duration, "--seed", seed, "--out", "o.parquet"])
    _assert_clean(code, capsys.readouterr().err)


def _positive_int(text: str) -> bool:
    try:
        return int(text) >= 1
    except ValueError:
        return False


@PROPERTY
@given(episodes=NUMBER_TEXT, eval_every=NUMBER_TEXT, threads=NUMBER_TEXT)
def test_train_numeric_options(work, capsys, episodes, eval_every, threads):
    # a valid combination would start training: keep at least one value invalid, which is what is tested
    assume(not all(_positive_int(v) for v in (episodes, eval_every, threads)))
    assume(not any(v.startswith("-") for v in (episodes, eval_every, threads)))
    import shutil

    shutil.rmtree("r", ignore_errors=True)  # examples share the folder: start each one without a run
    # and a one-second budget, should a combination the check above calls invalid parse after all (one did:
    # a training of 574 episodes on 574 threads hung the suite)
    code = run(["train", "--episodes", episodes, "--eval-every", eval_every, "--threads", threads,
                "--time-budget", "0.02", "--out", "r"])
    _assert_clean(code, capsys.readouterr().err)
    assert code == 0 or not Path("r").exists()  # a refused run writes nothing


@PROPERTY
@given(seeds=st.text(max_size=8), episodes=NUMBER_TEXT, setting=st.text(max_size=12), repeats=NUMBER_TEXT)
def test_sweep_options(work, capsys, seeds, episodes, setting, repeats):
    # an unreachable --address is the last check: whatever passes the others stops there, and nothing starts
    values = (seeds, episodes, setting, repeats)
    assume(not any(v.startswith("-") for v in values) and all("\x00" not in v for v in values))
    code = run(["sweep", "train", "--seeds", seeds, "--episodes", episodes, "--set", setting, "--repeats", repeats,
                "--address", "127.0.0.1:1", "--out", "sw"])
    err = capsys.readouterr().err
    _assert_clean(code, err)
    assert code == 2 and not Path("sw").exists()


@PROPERTY
@given(a=NUMBER_TEXT, fraction=NUMBER_TEXT)
def test_identify_numeric_options(work, capsys, a, fraction):
    assume(not a.startswith("-") and not fraction.startswith("-"))
    code = run(["identify", "--a", a, "--validation-fraction", fraction, "afile", "--out", "v.json"])
    _assert_clean(code, capsys.readouterr().err)


def _valid_files(root: Path) -> dict[str, bytes]:
    """One valid file of each kind the CLI reads, as bytes."""
    from asvctl.controllers.policy import default_policy_path
    from asvctl.model import VesselParams, vessel_to_json

    log_dir = root / "_src"
    log_dir.mkdir(exist_ok=True)
    assert run(["track", "--controller", "excitation", "--duration", "3", "--out", str(log_dir / "log.parquet")]) == 0
    files = {"vessel": vessel_to_json(VesselParams()).encode(), "scenario": json.dumps({"noise_std": 0.01}).encode(),
             "nmpc": json.dumps({"horizon": 20, "compile": "never"}).encode(),
             "log": (log_dir / "log.parquet").read_bytes(), "policy": default_policy_path().read_bytes(),
             "table": (EXAMPLES / "boat.csv").read_bytes()[:6000],  # the shipped boat logger's CSV, its first rows
             "mapping": (EXAMPLES / "boat-mapping.toml").read_bytes()}
    from asvctl.policyfile import export_pt2

    files["program"] = export_pt2(default_policy_path(), log_dir / "p.pt2").read_bytes()  # `asvctl export --pt2`
    try:  # a small MCAP bag, as tests/test_ingest.py writes them
        import pandas as pd
        from test_ingest import write_bag

        from asvctl.logs import read_log

        d = read_log(log_dir / "log.parquet").data.iloc[:20]
        bag = write_bag(log_dir / "bag", pd.DataFrame(d), "mcap")
        files["bag"] = next(bag.glob("*.mcap")).read_bytes()
    except ImportError:  # without rosbags: no bag kind
        pass
    return files


EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "field"
COMMANDS = {
    "table": ["import", "in.csv", "--out", "o.parquet"],
    "mapping": ["import", str(EXAMPLES / "boat.csv"), "--mapping", "in.toml", "--out", "o.parquet"],
    "bag": ["import", "in.mcap", "--odometry", "/boat/odom", "--thrust", "/boat/thrust_cmd", "--out", "o.parquet"],
    "vessel": ["track", "--vessel", "in.bin", "--duration", "0.5", "--out", "o.parquet"],
    "scenario": ["track", "--scenario", "in.json", "--duration", "0.5", "--out", "o.parquet"],
    "nmpc": ["track", "--controller", "nmpc", "--nmpc-config", "in.json", "--duration", "0.3", "--out", "o.parquet"],
    "log": ["identify", "in.bin", "--out", "v.json"],
    "policy": ["track", "--controller", "drl", "--policy", "in.bin", "--duration", "0.5", "--out", "o.parquet"],
    "program": ["track", "--controller", "drl", "--policy", "in.pt2", "--duration", "0.5", "--out", "o.parquet"],
}


_VALID: dict[str, bytes] = {}


@pytest.fixture
def valid_files(work):
    if not _VALID:
        _VALID.update(_valid_files(work))
    return _VALID


@PROPERTY
@given(kind=st.sampled_from(sorted(COMMANDS)), data=st.data())
def test_file_readers_on_random_and_truncated_files(work, valid_files, capsys, kind, data):  # noqa: ARG001
    assume(kind in _VALID)
    good = _VALID[kind]
    mode = data.draw(st.sampled_from(["random", "truncated", "flipped"]))
    if mode == "random":
        content = data.draw(st.binary(max_size=512))
    elif mode == "truncated":
        content = good[:data.draw(st.integers(0, max(len(good) - 1, 0)))]
    else:
        i = data.draw(st.integers(0, len(good) - 1))
        content = good[:i] + bytes([good[i] ^ 0xFF]) + good[i + 1:]
    argv = COMMANDS[kind]
    name = next(a for a in argv if a.startswith("in."))
    Path(name).write_bytes(content)
    code = run(argv)
    _assert_clean(code, capsys.readouterr().err)
    os.remove(name)
    if code == 2:
        assert not Path("o.parquet").exists()  # a refused import writes nothing
    Path("o.parquet").unlink(missing_ok=True)


@PROPERTY
@given(dt=NUMBER_TEXT, max_gap=NUMBER_TEXT, start=NUMBER_TEXT, end=NUMBER_TEXT)
def test_import_numeric_options(work, capsys, dt, max_gap, start, end):
    values = (dt, max_gap, start, end)
    assume(not any(v.startswith("-") for v in values) and all("\x00" not in v for v in values))
    code = run(["import", str(EXAMPLES / "boat.csv"), "--mapping", str(EXAMPLES / "boat-mapping.toml"), "--dt", dt,
                "--max-gap", max_gap, "--start", start, "--end", end, "--out", "o.parquet"])
    _assert_clean(code, capsys.readouterr().err)
    assert code == 0 or not Path("o.parquet").exists()
    Path("o.parquet").unlink(missing_ok=True)


@PROPERTY
@given(duration=NUMBER_TEXT, watchdog=NUMBER_TEXT, endpoint=st.text(max_size=24))
def test_run_and_serve_plant_options(work, capsys, duration, watchdog, endpoint):
    """Whatever the values, a one-line error or nothing: an endpoint that is no tcp/HOST:PORT is refused before any
    connection (a valid one is replaced, so that nothing waits for a vessel)."""
    values = (duration, watchdog, endpoint)
    assume(not any(v.startswith("-") for v in values) and all("\x00" not in v for v in values))
    from asvctl.messages import check_endpoint

    try:
        check_endpoint(endpoint, "--connect")
        endpoint = "tcp/nohost"  # valid: made invalid, so the numbers are checked and nothing connects
    except Exception:
        pass
    code = run(["run", "pid", "--connect", endpoint, "--duration", duration, "--watchdog", watchdog, "--wait", "0.1",
                "--out", "r.parquet"])
    _assert_clean(code, capsys.readouterr().err)
    assert code == 2 and not Path("r.parquet").exists()
    code = run(["serve-plant", "--listen", endpoint, "--duration", duration, "--drop", watchdog, "--wait", "0.1"])
    _assert_clean(code, capsys.readouterr().err)
    assert code == 2
