"""The closed loop in real time, over Zenoh: ``asvctl run`` (a controller on a live vessel) and
``asvctl serve-plant`` (the simulator as that vessel, for software in the loop). docs/deploy.md.

``run``: each odometry message is one control step. Its header stamp gives the step's time (the
reference is taken there, from the first message's stamp), the estimator turns the measurement into
the state the controller sees, the controller's thrusts go out at once on the thrust key. Every row is
appended to ``LOG.rows.csv`` and flushed as it goes (a killed run leaves it, readable by
``asvctl import``); a run that ends writes ``LOG`` (Parquet) and removes the CSV.

**Fail-safe**: zero thrust is sent and the event logged, and the run ends, when no odometry arrived for
``watchdog`` seconds, when a controller step overruns its deadline (the control period) twice in a
row, and on Ctrl-C or SIGTERM. Every late step is logged with its compute time.

``serve-plant``: the plant side of the one loop (:class:`asvctl.loop.Loop`, its controller seat on
the network) stepped at the control period by the wall clock; at each tick it applies the newest command that has arrived (after ``latency``), steps, and
publishes the measured state as odometry; ``drop`` loses that share of messages in each direction.
"""

from __future__ import annotations

import csv
import os
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .logs import EST, REF, STATE, THRUST
from .messages import ODOM_KEY, THRUST_KEY, decode_odometry, decode_thrust, encode_odometry, encode_thrust


# ---- the plant as a separate real-time process ------------------------------------------------------------

def serve_plant(listen: str, *, plant=None, scenario="calm", seed: int = 0, trajectory="sinusoid",
                duration: float = 60.0, drop: float = 0.0, latency: float = 0.0, dt: float = 0.1,
                odom_key: str = ODOM_KEY, thrust_key: str = THRUST_KEY, wait: float = 30.0, warn=None) -> dict:
    """Serve the simulated vessel on ``listen`` for ``duration`` s of plant time (after the first command or
    ``wait`` s). The vessel starts at rest on the trajectory's start, as ``track`` starts it, and is held there
    (published, not stepped) until the first command arrives: the wind and current do not move it while the
    controller starts."""
    from . import checks
    from .loop import Loop
    from .messages import check_endpoint, open_session
    from .model import VesselParams
    from .trajectories import make_trajectory

    check_endpoint(listen, "--listen")
    checks.number("duration", duration, low=dt, high=checks.DURATION_MAX, unit="s")
    checks.number("drop", drop, low=0.0, high=0.9)
    checks.number("latency", latency, low=0.0, high=10.0, unit="s")
    plant = plant or VesselParams()
    traj = make_trajectory(trajectory, seed=seed)
    ref0 = traj(np.array([0.0]))[0]
    loop = Loop(plant, scenario=scenario, estimator="none", dt=dt)  # the one loop, its controller seat remote
    loop.reset(np.array([ref0[0], ref0[1], ref0[2], 0.0, 0.0, 0.0]), seed)
    rng_in, rng_out = (np.random.default_rng(s) for s in np.random.SeedSequence([seed, 77]).spawn(2))  # one a thread
    inbox: deque = deque()  # (time it is delivered, thrusts)
    lock = threading.Lock()
    stats = {"published": 0, "dropped_out": 0, "received": 0, "dropped_in": 0, "steps": 0, "held": 0,
             "crowded_steps": 0}

    def on_thrust(sample) -> None:  # Zenoh's thread
        if rng_in.random() < drop:
            stats["dropped_in"] += 1
            return
        try:
            f = decode_thrust(bytes(sample.payload.to_bytes()))
        except Exception:  # a malformed message from the network is dropped, not fatal
            return
        with lock:
            inbox.append((time.monotonic() + latency, f))
        stats["received"] += 1

    session = open_session(listen=listen)
    try:
        session.declare_subscriber(thrust_key, on_thrust)
        pub = session.declare_publisher(odom_key)
        command = np.zeros(4)
        started = None  # the tick of the first command: the served duration counts from there
        warned = False
        steps = int(round(duration / dt))
        encode_odometry(0, np.zeros(6))  # the codec's first use (its type tables) before the clock starts
        t0 = time.monotonic()
        epoch0 = time.time_ns()
        k = 0
        deadline_wait = t0 + wait
        while started is None or k - started < steps:
            tick = t0 + k * dt
            now = time.monotonic()
            if tick > now:
                time.sleep(tick - now)
            with lock:
                arrived = 0
                while inbox and inbox[0][0] <= time.monotonic():
                    command = inbox.popleft()[1]
                    started = k if started is None else started
                    arrived += 1
            if arrived > 1:  # more commands than steps: a second controller on the key?
                stats["crowded_steps"] += 1
                # once, when it is the rule (a fifth of the steps), not jitter (a late command beside the next)
                if not warned and stats["crowded_steps"] >= 5 and stats["crowded_steps"] > 0.2 * (k - started + 1):
                    warned = True
                    if warn is not None:
                        warn(f"more than one command per step arrives on {thrust_key}: is a second controller "
                             "publishing there? the plant applies the newest")
            if started is not None and k > 0:  # held at its start until the first command: no drift
                loop.step(command)  # saturated at the plant's f_max, through its actuator
                stats["steps"] += 1  # the steps the vessel moved
            else:
                stats["held"] += 1  # the ticks it waited at its start
            if rng_out.random() < drop:
                stats["dropped_out"] += 1
            else:
                pub.put(encode_odometry(epoch0 + int(round(k * dt * 1e9)), loop.measurement))
                stats["published"] += 1
            if started is None and time.monotonic() > deadline_wait:
                raise InputError(f"no command arrived on {thrust_key} within {wait:g} s; nothing to serve (start "
                                 "`asvctl run` against this endpoint, or raise --wait)")
            k += 1
    finally:
        session.close()
    return stats


# ---- a controller on a live vessel ------------------------------------------------------------------------

class FailSafe(Exception):
    """The run stopped itself: zero thrust sent, the reason logged."""


@dataclass
class LiveResult:
    path: Path
    rows: int
    late_steps: int
    events: list = field(default_factory=list)
    stopped: str | None = None  # the fail-safe's reason, or None for a run that reached its duration


def run_live(controller, connect: str, *, trajectory="sinusoid", estimator="none", vessel=None,
             duration: float = 60.0, out="out/run.parquet", watchdog: float = 0.5, dt: float = 0.1,
             odom_key: str = ODOM_KEY, thrust_key: str = THRUST_KEY, first_timeout: float = 30.0,
             command: str | None = None, say=None) -> LiveResult:
    """Run ``controller`` against the vessel behind ``connect`` until ``duration`` s of its odometry passed."""
    from . import checks
    from .controllers import ControlContext, make_controller
    from .estimators import make_estimator
    from .messages import check_endpoint, open_session
    from .model import VesselParams, load_vessel, saturate
    from .trajectories import make_trajectory

    check_endpoint(connect, "--connect")
    checks.number("duration", duration, low=dt, high=checks.DURATION_MAX, unit="s")
    checks.number("watchdog", watchdog, low=dt, high=60.0, unit="s")
    checks.number("wait", first_timeout, low=0.1, high=3600.0, unit="s")
    out = checks.output_file(out)
    model = load_vessel(vessel) if vessel is not None else VesselParams()
    traj = make_trajectory(trajectory)
    ctrl = make_controller(controller) if isinstance(controller, str) else controller
    est = make_estimator(estimator)
    from .loop import check_trained_estimator, disturbance_source

    check_trained_estimator(ctrl, est.name)  # a policy trained behind the EKF, run on raw measurements: warned
    out.parent.mkdir(parents=True, exist_ok=True)
    rows_path = out.with_name(out.name + ".rows.csv")
    inbox: deque = deque(maxlen=1000)
    arrived = threading.Event()

    def on_odom(sample) -> None:
        inbox.append((time.monotonic(), bytes(sample.payload.to_bytes())))
        arrived.set()

    events: list[dict] = []
    late = 0
    rows = 0
    stopped, error = None, None
    session = open_session(connect=connect)
    pub = None
    estimated = est.name != "none"  # the estimate the controller saw, as track logs it
    columns = ["t", *STATE, *THRUST, *REF, *(EST if estimated else []), "compute_time_s", "feedback_time_s",
               "late", "stamp_ns"]
    fh = open(rows_path, "w", newline="")
    writer = csv.writer(fh)
    writer.writerow(columns)
    fh.flush()

    def event(kind: str, t: float, **info) -> None:
        events.append({"event": kind, "t": round(t, 6), **info})

    try:
        encode_thrust(np.zeros(4)), decode_odometry(encode_odometry(0, np.zeros(6)))  # the codec warmed up
        # before the first odometry (its step is then on time); the estimator's disturbance and forecast are read
        # when the controller asks, after the first odometry has started the estimator
        z = np.zeros(6)  # the last odometry's state: the raw measurement a controller may ask for
        ctrl.reset(ControlContext(model, traj, dt, 0, measurement=lambda: z, **disturbance_source(est)))
        prepare = getattr(ctrl, "prepare", None)  # a plug-in controller need not have it
        session.declare_subscriber(odom_key, on_odom)
        pub = session.declare_publisher(thrust_key)
        if say is not None:
            say(f"waiting for odometry on {odom_key} from {connect} (up to {first_timeout:g} s, --wait)")
        first_stamp = None
        last_arrival = time.monotonic()
        give_up = last_arrival + first_timeout
        thrust = np.zeros(4)
        overruns = 0
        t = 0.0
        while True:
            if not inbox:
                arrived.clear()
                limit = (give_up if first_stamp is None else last_arrival + watchdog) - time.monotonic()
                if limit <= 0 or not arrived.wait(limit):
                    if first_stamp is None:
                        raise InputError(f"no odometry on {odom_key} from {connect} within {first_timeout:g} s; "
                                         "is the vessel (or asvctl serve-plant) publishing there? (--wait "
                                         "waits longer)")
                    raise FailSafe(f"no odometry for {watchdog:g} s")
                continue
            arrival, payload = inbox.popleft()
            last_arrival = arrival
            try:
                stamp, z = decode_odometry(payload)
            except Exception:
                event("bad_message", t)
                continue
            if first_stamp is None:
                first_stamp = stamp
                seen = est.reset(model, dt, z)
                k_prev = 0
            t = (stamp - first_stamp) * 1e-9
            if t > duration - 0.5 * dt:
                break
            k = int(round(t / dt))
            if k != 0:
                if k <= k_prev:
                    event("stale_odometry", t)
                    continue
                if k > k_prev + 1:
                    event("missed_odometry", t, steps=k - k_prev - 1)
                seen = est.update(z, thrust)
            k_prev = k
            tic = time.perf_counter()
            f = ctrl.act(t, seen)
            compute = time.perf_counter() - tic
            thrust = np.asarray(saturate(np.asarray(f, dtype=float), model.f_max), dtype=float)
            if not np.isfinite(thrust).all():  # never sent to a boat: the fail-safe's zero thrust instead
                raise FailSafe(f"the controller returned a non-finite thrust {thrust.tolist()} at t = {t:.1f} s")
            pub.put(encode_thrust(thrust))
            feedback = time.monotonic() - arrival
            tic = time.perf_counter()
            if prepare is not None:  # the thrust is out: the next step's preparation (an NMPC's next QP)
                prepare()
            compute += time.perf_counter() - tic
            is_late = feedback > dt
            if is_late:
                late += 1
                overruns += 1
                event("late_step", t, compute_time_s=compute, feedback_time_s=feedback)
            else:
                overruns = 0
            ref = traj(np.array([t]))[0]
            writer.writerow([f"{t:.6f}", *map(repr, map(float, z)), *map(repr, map(float, thrust)),
                             *map(repr, map(float, ref)), *(map(repr, map(float, seen)) if estimated else []),
                             repr(compute), repr(feedback), int(is_late), stamp])
            fh.flush()
            rows += 1
            if overruns >= 2:
                raise FailSafe("the controller overran its deadline twice in a row")
    except FailSafe as exc:
        stopped = str(exc)
    except KeyboardInterrupt:
        stopped = "interrupted (Ctrl-C or SIGTERM)"
    except Exception as exc:  # the rows so far are kept; with none (no vessel, an early error) it is raised below
        error = exc
        stopped = f"error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    finally:
        if stopped is not None:
            _zero(pub)
            event("fail_safe", t if rows else 0.0, reason=stopped)
        fh.close()
        session.close()
    if error is not None and not rows:  # nothing half-written left behind
        rows_path.unlink(missing_ok=True)
        raise error
    result = LiveResult(out, rows, late, events, stopped)
    _write_run_log(rows_path, out, result, controller=ctrl, estimator=est, trajectory=traj, model=model,
                   connect=connect, keys={"odometry": odom_key, "thrust": thrust_key}, dt=dt, watchdog=watchdog,
                   command=command)
    return result


def _zero(pub) -> None:
    """Zero thrust, sent more than once: a lossy link may drop one."""
    if pub is not None:
        for _ in range(3):
            pub.put(encode_thrust(np.zeros(4)))


def _write_run_log(rows_path: Path, out: Path, res: LiveResult, *, controller, estimator, trajectory, model,
                   connect, keys, dt, watchdog, command) -> None:
    """The rows as a field log (Parquet, atomic), its metadata saying what ran; the CSV removed after."""
    import pandas as pd

    from .logs import make_meta, write_log

    data = pd.read_csv(rows_path)
    if data.empty:
        os.unlink(rows_path)
        raise InputError(f"the run ended before its first step ({res.stopped or 'no odometry'}); nothing written")
    meta = make_meta(field_log=True, live=True, controller={"name": controller.name,
                                                            "settings": controller.settings()},
                     trajectory=trajectory.to_dict(), vessel=model.to_dict(), estimator=estimator.name, dt=dt,
                     duration=float(data.t.iloc[-1] + dt), command=command,
                     run={"connect": connect, "keys": keys, "watchdog_s": watchdog, "late_steps": res.late_steps,
                          "events": res.events, "stopped": res.stopped})
    write_log(out, data.drop(columns=["stamp_ns"]), meta)
    os.unlink(rows_path)


def events_summary(events: list[dict]) -> str:
    counts: dict[str, int] = {}
    for e in events:
        counts[e["event"]] = counts.get(e["event"], 0) + 1
    return ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in counts.items()) or "none"
