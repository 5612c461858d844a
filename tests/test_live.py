"""`asvctl run` against `asvctl serve-plant` over Zenoh on loopback, in real time; the fail-safe.

Loopback endpoints only, multicast scouting off (asvctl.messages.open_session); every process and
session is bounded in time and stops by itself. Real time: these tests mostly sleep (a few CPU-seconds).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from asvctl.logs import read_log

pytest.importorskip("zenoh")
pytest.importorskip("rosbags")

CLI = [sys.executable, "-m", "asvctl"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _plant(port: int, *args) -> subprocess.Popen:
    return subprocess.Popen([*CLI, "serve-plant", "--listen", f"tcp/127.0.0.1:{port}", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _mean_error(path) -> float:
    from asvctl.metrics import log_metrics

    return log_metrics(read_log(path)).mean_error


def test_live_loops_track_as_offline_and_the_watchdog_stops_when_the_plant_is_killed(tmp_path):
    """Three vessels served at once (the loops mostly sleep: one test's wall time, not three), 8 s in calm water:
    pid and nmpc track within 1.2x of their offline `track` (the exchange is deterministic here, so in practice
    equally); pid with 10 % of messages lost each way and 50 ms added goes on and logs the missed odometry, then
    its plant process is killed and the watchdog zeroes the thrusters and ends the run with its log."""
    lossy = ["--drop", "0.1", "--latency", "0.05", "--seed", "3"]
    cases = {"pid": ("pid", ["--duration", "9"]), "nmpc": ("nmpc", ["--duration", "9"]),
             "lossy": ("pid", ["--duration", "60", *lossy])}
    plants, runs = {}, {}
    for name, (controller, plant_args) in cases.items():
        port = free_port()
        plants[name] = _plant(port, *plant_args)
        runs[name] = subprocess.Popen([*CLI, "run", controller, "--connect", f"tcp/127.0.0.1:{port}", "--duration",
                                       "8" if name != "lossy" else "60", "--out", str(tmp_path / f"{name}.parquet")],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rows = tmp_path / "lossy.parquet.rows.csv"
    deadline = time.time() + 60
    while time.time() < deadline and (not rows.exists() or len(rows.read_text().splitlines()) < 60):
        time.sleep(0.2)
    plants["lossy"].kill()
    killed = time.monotonic()
    _, err = runs["lossy"].communicate(timeout=60)
    waited = time.monotonic() - killed
    assert runs["lossy"].returncode == 1, err
    assert "fail-safe: no odometry for 0.5 s; zero thrust sent" in err and waited < 5
    log = read_log(tmp_path / "lossy.parquet")
    kinds = [e["event"] for e in log.meta["run"]["events"]]
    assert "missed_odometry" in kinds and kinds[-1] == "fail_safe"
    assert log.meta["run"]["stopped"] == "no odometry for 0.5 s"
    assert len(log.data) >= 50 and not rows.exists()
    (tmp_path / "lossy.parquet").unlink()

    for name in ("pid", "nmpc"):
        out, err = runs[name].communicate(timeout=60)
        plants[name].communicate(timeout=60)
        assert runs[name].returncode == 0, err
        assert "80 steps" in out, out
        off = subprocess.run([*CLI, "track", "-c", name, "--duration", "8", "--out",
                              str(tmp_path / f"{name}-t.parquet")], capture_output=True, text=True, timeout=120)
        assert off.returncode == 0, off.stderr
        live, offline = _mean_error(tmp_path / f"{name}.parquet"), _mean_error(tmp_path / f"{name}-t.parquet")
        assert live <= 1.2 * offline and offline <= 1.2 * live, (name, live, offline)
        log = read_log(tmp_path / f"{name}.parquet")
        assert log.meta["field_log"] and log.meta["live"] and log.meta["run"]["stopped"] is None
        assert {"compute_time_s", "feedback_time_s", "late"} <= set(log.data.columns)
        assert not (tmp_path / f"{name}.parquet.rows.csv").exists()
    # report of the folder: each live log beside its offline one, with the compare's metrics
    from typer.testing import CliRunner

    from asvctl.cli import app

    rep = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert rep.exit_code == 0, rep.output
    md = (tmp_path / "report.md").read_text()
    assert f"| pid | {_mean_error(tmp_path / 'pid.parquet'):.4f} |" in md and "pid: run, controller pid" in md
    assert f"| nmpc-t | {_mean_error(tmp_path / 'nmpc-t.parquet'):.4f} |" in md and "nmpc-t: simulated" in md


def test_the_fail_safe_sends_zero_thrust(tmp_path):
    """The vessel side played by this test: odometry for 1 s, then silence; the thrusts the run sent, as
    received, end with zeros."""
    from asvctl.live import run_live
    from asvctl.messages import decode_thrust, encode_odometry, open_session

    port = free_port()
    session = open_session(listen=f"tcp/127.0.0.1:{port}")
    got = []
    session.declare_subscriber("asvctl/thrust", lambda s: got.append(decode_thrust(bytes(s.payload.to_bytes()))))
    pub = session.declare_publisher("asvctl/odom")
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("r", run_live(
        "pid", f"tcp/127.0.0.1:{port}", duration=30, watchdog=0.4, out=tmp_path / "r.parquet")))
    runner.start()
    time.sleep(1.0)  # the run connects
    from asvctl.trajectories import make_trajectory

    ref = make_trajectory("sinusoid")(np.array([0.0]))[0]
    q = np.array([ref[0] + 0.3, ref[1], ref[2], 0.0, 0.0, 0.0])  # 0.3 m off: the controller pushes
    for k in range(10):
        pub.put(encode_odometry(1_765_000_000_000_000_000 + k * 100_000_000, q))
        time.sleep(0.1)
    runner.join(timeout=10)
    session.close()
    res = result["r"]
    assert res.stopped == "no odometry for 0.4 s" and res.rows == 10
    assert len(got) >= 11 and np.abs(got[0]).max() > 0.1  # it pushed, then
    np.testing.assert_array_equal(got[-1], np.zeros(4))  # zero thrust


def test_sigterm_zeroes_and_writes_the_log_and_kill_9_leaves_rows_import_reads(tmp_path):
    port = free_port()
    plant = _plant(port, "--duration", "60")
    run = subprocess.Popen([*CLI, "run", "pid", "--connect", f"tcp/127.0.0.1:{port}", "--duration", "60",
                            "--out", str(tmp_path / "a.parquet")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    rows = tmp_path / "a.parquet.rows.csv"
    deadline = time.time() + 60
    while time.time() < deadline and (not rows.exists() or len(rows.read_text().splitlines()) < 20):
        time.sleep(0.1)
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=30)
    assert run.returncode == 130 and "fail-safe: interrupted (Ctrl-C or SIGTERM); zero thrust sent" in err, err
    assert read_log(tmp_path / "a.parquet").meta["run"]["stopped"].startswith("interrupted")
    # kill -9: no Parquet, but the rows so far, which `asvctl import` reads (asvctl's own columns)
    run = subprocess.Popen([*CLI, "run", "pid", "--connect", f"tcp/127.0.0.1:{port}", "--duration", "60",
                            "--out", str(tmp_path / "b.parquet")], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    rows = tmp_path / "b.parquet.rows.csv"
    deadline = time.time() + 60
    while time.time() < deadline and (not rows.exists() or len(rows.read_text().splitlines()) < 20):
        time.sleep(0.1)
    os.kill(run.pid, signal.SIGKILL)
    run.wait(timeout=30)
    plant.kill()
    plant.wait(timeout=30)
    assert not (tmp_path / "b.parquet").exists()
    res = subprocess.run([*CLI, "import", str(rows), "--out", str(tmp_path / "b.parquet")], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert len(read_log(tmp_path / "b.parquet").data) >= 19


@pytest.mark.parametrize("args, message", [
    (["run", "pid", "--connect", "127.0.0.1:7447"], "--connect '127.0.0.1:7447' is not a Zenoh endpoint; write it as "
                                                     "tcp/HOST:PORT"),
    (["run", "pid", "--connect", "tcp/127.0.0.1:7447", "--watchdog", "0"], "--watchdog must be"),
    (["serve-plant", "--listen", "tcp/127.0.0.1:99999"], "--listen 'tcp/127.0.0.1:99999' is not a Zenoh endpoint"),
    (["serve-plant", "--listen", "tcp/127.0.0.1:7447", "--drop", "1.5"], "--drop must be"),
])
def test_bad_endpoints_and_numbers_are_one_line_errors(tmp_path, args, message):
    res = subprocess.run([*CLI, *args, *(["--out", str(tmp_path / "o.parquet")] if args[0] == "run" else [])],
                         capture_output=True, text=True, timeout=60)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and message in lines[0], res.stderr
    assert not (tmp_path / "o.parquet").exists()


def test_run_with_no_vessel_says_so(tmp_path):
    from asvctl.errors import InputError
    from asvctl.live import run_live

    port = free_port()
    with pytest.raises(InputError, match="no odometry on asvctl/odom from tcp/127.0.0.1:.* within 1 s; is the vessel"):
        run_live("pid", f"tcp/127.0.0.1:{port}", duration=5, out=tmp_path / "o.parquet", first_timeout=1.0)
    assert not (tmp_path / "o.parquet").exists() and not (tmp_path / "o.parquet.rows.csv").exists()
