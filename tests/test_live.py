"""`asvctl run` against `asvctl serve-plant` over Zenoh on loopback, in real time; the fail-safe.

Loopback endpoints only, multicast scouting off (asvctl.messages.open_session); every process and
session is bounded in time and stops by itself. Real time: these tests mostly sleep (a few CPU-seconds).
"""

from __future__ import annotations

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


def _wait_rows(path, n: int, timeout: float = 60) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline and (not path.exists() or len(path.read_text().splitlines()) < n + 1):
        time.sleep(0.1)


def test_live_loops_track_as_the_offline_track(tmp_path):
    """pid and nmpc, 5 s in calm water each, at once: serve_plant and run_live on loopback in this process
    (threads). Each within 1.2x of the same controller's offline run (the exchange is deterministic here, so
    in practice equal)."""
    from asvctl.controllers import make_controller
    from asvctl.evaluate import run_tracking
    from asvctl.live import run_live, serve_plant
    from asvctl.metrics import log_metrics
    from asvctl.trajectories import make_trajectory

    results, threads = {}, []
    for name in ("pid", "nmpc"):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        threads.append(threading.Thread(target=serve_plant, args=(endpoint,), kwargs={"duration": 6.0},
                                        daemon=True))
        threads.append(threading.Thread(target=lambda n=name, e=endpoint: results.setdefault(n, run_live(
            n, e, duration=5.0, out=tmp_path / f"{n}.parquet")), daemon=True))
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    for name in ("pid", "nmpc"):
        res = results[name]
        assert res.stopped is None and res.rows == 50, (name, res)
        offline = run_tracking(make_controller(name), make_trajectory("sinusoid"), duration=5.0)
        live, off = _mean_error(tmp_path / f"{name}.parquet"), log_metrics(offline).mean_error
        assert live <= 1.2 * off and off <= 1.2 * live, (name, live, off)
        log = read_log(tmp_path / f"{name}.parquet")
        assert log.meta["field_log"] and log.meta["live"] and log.meta["run"]["stopped"] is None
        assert {"compute_time_s", "feedback_time_s", "late"} <= set(log.data.columns)
        assert not (tmp_path / f"{name}.parquet.rows.csv").exists()
        if name == "pid":
            from asvctl.logs import write_log

            write_log(tmp_path / "offline.parquet", offline.data, offline.meta)
            pid_live, pid_off = live, off
    # report of a folder of logs: the live ones beside a simulated one, the same metrics
    from typer.testing import CliRunner

    from asvctl.cli import app

    rep = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert rep.exit_code == 0, rep.output
    md = (tmp_path / "report.md").read_text()
    assert f"| pid | {pid_live:.4f} |" in md and f"| offline | {pid_off:.4f} |" in md
    assert "pid: run, controller pid" in md and "offline: simulated" in md


def test_drops_latency_a_killed_plant_sigterm_and_kill_9_at_once(tmp_path):
    """Separate processes, all at once (they mostly sleep). (a) 10 % of messages lost each way and 50 ms added:
    the run goes on and logs the missed odometry; its plant process is then killed and the watchdog zeroes the
    thrusters and ends the run with its log. (b) SIGTERM: zero thrust, exit 130, the log written. (c) kill -9:
    no Parquet, but the rows so far, which `asvctl import` reads."""
    runs, plants = {}, {}
    for name, extra in (("lossy", ["--drop", "0.1", "--latency", "0.05", "--seed", "3"]), ("term", []),
                        ("nine", [])):
        port = free_port()
        plants[name] = _plant(port, "--duration", "60", *extra)
        runs[name] = subprocess.Popen([*CLI, "run", "pid", "--connect", f"tcp/127.0.0.1:{port}", "--duration", "60",
                                       "--watchdog", "0.5", "--out", str(tmp_path / f"{name}.parquet")],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for name in runs:
        _wait_rows(tmp_path / f"{name}.parquet.rows.csv", 25 if name == "lossy" else 12)
        if name == "lossy":
            plants[name].kill()
            killed = time.monotonic()
        elif name == "term":
            runs[name].send_signal(signal.SIGTERM)
        else:
            runs[name].kill()
    _, err = runs["lossy"].communicate(timeout=60)
    assert runs["lossy"].returncode == 1, err
    assert "fail-safe: no odometry for 0.5 s; zero thrust sent" in err and time.monotonic() - killed < 8
    log = read_log(tmp_path / "lossy.parquet")
    kinds = [e["event"] for e in log.meta["run"]["events"]]
    assert "missed_odometry" in kinds and kinds[-1] == "fail_safe"
    assert log.meta["run"]["stopped"] == "no odometry for 0.5 s"
    assert len(log.data) >= 20 and not (tmp_path / "lossy.parquet.rows.csv").exists()

    _, err = runs["term"].communicate(timeout=30)
    assert runs["term"].returncode == 130 and "fail-safe: interrupted (Ctrl-C or SIGTERM); zero thrust sent" in err
    assert read_log(tmp_path / "term.parquet").meta["run"]["stopped"].startswith("interrupted")

    runs["nine"].wait(timeout=30)
    for p in plants.values():
        p.kill()
        p.wait(timeout=30)
    assert not (tmp_path / "nine.parquet").exists()
    from typer.testing import CliRunner

    from asvctl.cli import app

    res = CliRunner().invoke(app, ["import", str(tmp_path / "nine.parquet.rows.csv"), "--out",
                                   str(tmp_path / "nine.parquet")])
    assert res.exit_code == 0, res.output
    assert len(read_log(tmp_path / "nine.parquet").data) >= 11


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


@pytest.mark.parametrize("args, message", [
    (["run", "pid", "--connect", "127.0.0.1:7447"], "--connect '127.0.0.1:7447' is not a Zenoh endpoint; write it as "
                                                     "tcp/HOST:PORT"),
    (["run", "pid", "--connect", "tcp/127.0.0.1:7447", "--watchdog", "0"], "--watchdog must be"),
    (["serve-plant", "--listen", "tcp/127.0.0.1:99999"], "--listen 'tcp/127.0.0.1:99999' is not a Zenoh endpoint"),
    (["serve-plant", "--listen", "tcp/127.0.0.1:7447", "--drop", "1.5"], "--drop must be"),
])
def test_bad_endpoints_and_numbers_are_one_line_errors(tmp_path, capsys, args, message):
    from asvctl.cli import run

    code = run([*args, *(["--out", str(tmp_path / "o.parquet")] if args[0] == "run" else [])])
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "o.parquet").exists()


def test_run_with_no_vessel_says_so(tmp_path):
    from asvctl.errors import InputError
    from asvctl.live import run_live

    port = free_port()
    with pytest.raises(InputError, match="no odometry on asvctl/odom from tcp/127.0.0.1:.* within 1 s; is the vessel"):
        run_live("pid", f"tcp/127.0.0.1:{port}", duration=5, out=tmp_path / "o.parquet", first_timeout=1.0)
    assert not (tmp_path / "o.parquet").exists() and not (tmp_path / "o.parquet.rows.csv").exists()


def test_serve_plant_with_no_controller_says_so_and_warns_of_a_second_one():
    from asvctl.errors import InputError
    from asvctl.live import serve_plant
    from asvctl.messages import encode_thrust, open_session

    with pytest.raises(InputError, match=r"no command arrived on asvctl/thrust within 0.5 s; nothing to serve"):
        serve_plant(f"tcp/127.0.0.1:{free_port()}", duration=5, wait=0.5)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    warnings_seen, stats = [], {}
    plant = threading.Thread(target=lambda: stats.update(serve_plant(endpoint, duration=1.5, warn=warnings_seen.append)))
    plant.start()
    time.sleep(0.5)
    session = open_session(connect=endpoint)
    pub = session.declare_publisher("asvctl/thrust")
    for _ in range(40):  # two controllers: two commands every 50 ms against the plant's 100 ms steps
        pub.put(encode_thrust(np.zeros(4)))
        pub.put(encode_thrust(np.ones(4)))
        time.sleep(0.05)
    plant.join(timeout=10)
    session.close()
    assert stats["crowded_steps"] >= 5
    assert warnings_seen == ["more than one command per step arrives on asvctl/thrust: is a second controller "
                             "publishing there? the plant applies the newest"]


def test_run_drl_on_raw_measurements_warns_and_an_absent_vessel_is_named(tmp_path, capsys):
    from asvctl.cli import run

    code = run(["run", "drl", "--connect", f"tcp/127.0.0.1:{free_port()}", "--wait", "0.5", "--out",
                str(tmp_path / "new" / "r.parquet")])
    err = " ".join(capsys.readouterr().err.split())
    assert code == 2 and "was trained on the ekf estimate but this run gives it the raw measurements" in err
    assert "waiting for odometry on asvctl/odom" in err and "within 0.5 s; is the vessel" in err
    assert not list((tmp_path / "new").iterdir())


def test_a_non_finite_thrust_is_never_sent(tmp_path):
    """A controller that returns NaN on its third step (a plug-in, or a solver gone wrong): the run stops in its
    fail-safe with the reason, and no NaN reaches the vessel: what it received is finite, ending with zeros."""
    from asvctl.controllers import Controller
    from asvctl.live import run_live
    from asvctl.messages import decode_thrust, encode_odometry, open_session

    class Breaks(Controller):
        name = "breaks"

        def reset(self, ctx):
            super().reset(ctx)
            self.k = 0

        def act(self, t, q):
            self.k += 1
            return np.full(4, np.nan) if self.k == 3 else np.ones(4)

    port = free_port()
    session = open_session(listen=f"tcp/127.0.0.1:{port}")
    got = []
    session.declare_subscriber("asvctl/thrust", lambda s: got.append(decode_thrust(bytes(s.payload.to_bytes()))))
    pub = session.declare_publisher("asvctl/odom")
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("r", run_live(
        Breaks(), f"tcp/127.0.0.1:{port}", duration=30, watchdog=2.0, out=tmp_path / "r.parquet")))
    runner.start()
    time.sleep(1.0)
    for k in range(6):
        pub.put(encode_odometry(1_765_000_000_000_000_000 + k * 100_000_000, np.zeros(6)))
        time.sleep(0.1)
    runner.join(timeout=10)
    session.close()
    res = result["r"]
    assert res.stopped.startswith("the controller returned a non-finite thrust [nan, nan, nan, nan] at t = 0.2 s")
    assert got and all(np.isfinite(f).all() for f in got)
    np.testing.assert_array_equal(got[-1], np.zeros(4))


def test_a_live_nmpc_takes_the_estimators_disturbance(tmp_path):
    """run --estimator ekf with nmpc-offset-free:disturbance_source=estimator: the controller's context holds the
    live estimator's disturbance (it was refused before the first odometry), and it tracks as offline."""
    from asvctl.controllers import make_controller
    from asvctl.evaluate import run_tracking
    from asvctl.live import run_live, serve_plant
    from asvctl.metrics import log_metrics
    from asvctl.trajectories import make_trajectory

    spec = "nmpc-offset-free:disturbance_source=estimator"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    plant = threading.Thread(target=serve_plant, args=(endpoint,), kwargs={"duration": 5.0}, daemon=True)
    plant.start()
    res = run_live(spec, endpoint, estimator="ekf", duration=4.0, out=tmp_path / "live.parquet")
    plant.join(timeout=30)
    assert res.stopped is None and res.rows == 40, res
    offline = run_tracking(make_controller(spec), make_trajectory("sinusoid"), duration=4.0, estimator="ekf")
    live, off = _mean_error(tmp_path / "live.parquet"), log_metrics(offline).mean_error
    assert live <= 1.2 * off and off <= 1.2 * live, (live, off)


def test_a_live_controller_is_offered_the_raw_odometry_beside_the_estimate(tmp_path):
    """run --estimator ekf: a controller's context offers the step's raw measurement (the odometry the
    estimator was given, the log's state columns) beside the estimate it acts on (the log's estimate columns),
    as track does; the hybrid blend gives it to a policy trained on the raw measurements."""
    from asvctl.controllers.base import Controller
    from asvctl.live import run_live, serve_plant
    from asvctl.logs import EST, STATE

    class Recording(Controller):
        name = "recording"

        def reset(self, ctx):
            super().reset(ctx)
            self.raw, self.seen = [], []

        def act(self, t, q):
            self.raw.append(np.array(self.ctx.measurement(), dtype=float))
            self.seen.append(np.array(q, dtype=float))
            return np.full(4, 0.5)

    rec = Recording()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    plant = threading.Thread(target=serve_plant, args=(endpoint,), kwargs={"duration": 4.0, "scenario": "paper"},
                             daemon=True)
    plant.start()
    res = run_live(rec, endpoint, estimator="ekf", duration=3.0, out=tmp_path / "live.parquet")
    plant.join(timeout=30)
    assert res.stopped is None, res
    data = read_log(tmp_path / "live.parquet").data
    np.testing.assert_allclose(np.array(rec.raw), data[list(STATE)].to_numpy(), atol=1e-9)
    np.testing.assert_allclose(np.array(rec.seen), data[list(EST)].to_numpy(), atol=1e-9)
    assert np.abs(np.array(rec.raw) - np.array(rec.seen)).max() > 1e-4  # under `paper` the two differ


def test_the_served_vessel_waits_at_its_start_for_the_first_command(tmp_path):
    """serve-plant holds the vessel at the trajectory's start until a command arrives: a controller that
    connects late, under a steady 0.25 m/s current and no noise, first sees the start at rest (without the
    hold the current carried it 9 cm in the 1.5 s it waited)."""
    import json

    from asvctl.live import run_live, serve_plant
    from asvctl.logs import STATE
    from asvctl.trajectories import make_trajectory

    scenario = tmp_path / "current.json"
    scenario.write_text(json.dumps({"schema": "asvctl.scenario/1", "name": "current", "current": {"steady": 0.25}}))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    plant = threading.Thread(target=serve_plant, args=(endpoint,), kwargs={"duration": 3.0, "scenario": str(scenario)},
                             daemon=True)
    plant.start()
    time.sleep(1.5)  # the plant publishes; nobody commands yet
    res = run_live("pid", endpoint, duration=2.0, out=tmp_path / "live.parquet")
    plant.join(timeout=30)
    assert res.stopped is None, res
    first = read_log(tmp_path / "live.parquet").data[list(STATE)].to_numpy()[0]
    ref0 = make_trajectory("sinusoid")(np.array([0.0]))[0]
    np.testing.assert_allclose(first, [ref0[0], ref0[1], ref0[2], 0, 0, 0], atol=1e-9)
