"""The ``asvctl`` command line: parse options, call the library, print with rich.

Every library error (:class:`asvctl.errors.AsvctlError`) becomes one line on
stderr and exit code 2; nothing else in the package imports typer or rich.
"""

from __future__ import annotations

import functools
import os
import math
import sys
from pathlib import Path
from typing import Callable, Optional

import time

import typer
from enum import Enum
from typer.core import TyperCommand

from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from .errors import AsvctlError
from .estimators import ESTIMATOR_NAMES
from .registry import parse_spec, parse_value, split_top_level

app = typer.Typer(no_args_is_help=True, rich_markup_mode="rich",
                  help="Trajectory-tracking control of small autonomous surface vessels.")
console = Console(emoji=False)  # a user's ":b:" stays text
err_console = Console(stderr=True, emoji=False)

#: library argument names whose flag is not ``--`` + the name with dashes
FLAGS = {"out_dir": "--out", "run_dir": "--out", "validation_fraction": "--validation-fraction"}


def H(text: str) -> str:
    """Help text with its brackets kept: units like [s] and [m] are not rich markup."""
    return escape(text)


def _choices(name: str, values) -> type[Enum]:
    """A CLI choice type from a library tuple (the one list of those names)."""
    return Enum(name, {v.replace("-", "_"): v for v in values}, type=str)


from .controllers.nmpc import SOLVERS  # noqa: E402  (the library tuples the choices come from)
from .identify import LAGS, MEASURED, METHODS, MODELS, RESIDUALS  # noqa: E402
from .rl.export import ALGORITHMS  # noqa: E402
from .rl.reward import ENERGY_NORMS, REWARDS  # noqa: E402
from .metrics import CRITERIA  # noqa: E402

Reward = _choices("Reward", REWARDS)
EnergyNorm = _choices("EnergyNorm", ENERGY_NORMS)
Algo = _choices("Algo", ALGORITHMS)
Method = _choices("Method", METHODS)
IdModel = _choices("IdModel", MODELS)
Measured = _choices("Measured", MEASURED)
Lag = _choices("Lag", LAGS)
Residual = _choices("Residual", RESIDUALS)
Solver = _choices("Solver", SOLVERS)

EST_HELP = ("State estimator between the measurements and the controller: " + " | ".join(ESTIMATOR_NAMES)
            + " (on the --vessel model), a plug-in or package.module:Class; settings as NAME:key=value "
              "(docs/estimator.md).")


class ListOptionsCommand(TyperCommand):
    """A command whose several-value options read every value up to the next option.

    ``--trajectory sinusoid c-curve line`` is read as ``--trajectory sinusoid --trajectory c-curve
    --trajectory line`` (the repeated form works too). Positional arguments go before such options.
    """

    def parse_args(self, ctx, args):
        multi = {o for p in self.params if getattr(p, "multiple", False) for o in getattr(p, "opts", ())}
        out: list[str] = []
        current, filled = None, False
        for k, a in enumerate(args):
            if a == "--":
                out += args[k:]
                break
            if a.startswith("-") and len(a) > 1 and not a[1:].replace(".", "", 1).isdigit():
                current, filled = (a if a in multi else None), False
                out.append(a)
            elif current is not None:
                if filled:
                    out.append(current)
                out.append(a)
                filled = True
            else:
                out.append(a)
        return super().parse_args(ctx, out)


def _complete_controllers(incomplete: str) -> list[str]:
    from .controllers import controller_names

    return [n for n in controller_names() if n.startswith(incomplete)]


def _complete_estimators(incomplete: str) -> list[str]:
    from .estimators import ESTIMATORS

    return [n for n in ESTIMATORS.names() if n.startswith(incomplete)]


def _complete_trajectories(incomplete: str) -> list[str]:
    from .trajectories import TRAJECTORIES

    return [n for n in TRAJECTORIES.names() if n.startswith(incomplete)]


def _complete_scenarios(incomplete: str) -> list[str]:
    from .disturbances import SCENARIOS

    return [n for n in SCENARIOS if n.startswith(incomplete)] + [str(p) for p in Path(".").glob(f"{incomplete}*.json")]


def _version(value: bool) -> None:
    if value:
        from . import __version__

        console.print(f"asvctl {__version__}", markup=False)
        raise typer.Exit(0)


@app.callback()
def _root(version: bool = typer.Option(False, "--version", is_eager=True, callback=_version,
                                       help="Print the version and exit.")) -> None:
    """asvctl: logs -> identify -> vessel file -> train -> policy -> track / compare -> report."""


def _error(message: str) -> None:
    """One line on stderr (never wrapped, never parsed as rich markup)."""
    err_console.print("error: " + " ".join(str(message).split()), style="bold red", markup=False, highlight=False,
                      soft_wrap=True)


def _one_line_errors(fn: Callable) -> Callable:
    """Library errors and file-system errors become one line and exit 2; anything else one line and exit 1."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from .errors import InputError

        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
        except InputError as exc:  # library argument names become flags
            _error(exc.for_cli(FLAGS))
            raise typer.Exit(2) from None
        except AsvctlError as exc:
            _error(str(exc))
            raise typer.Exit(2) from None
        except OSError as exc:  # a disk that is full, a path that vanished, permissions changed mid-run
            where = f"{exc.filename}: " if exc.filename else ""
            _error(f"{where}{exc.strerror or exc}; check the path and free space, then rerun")
            raise typer.Exit(2) from None
        except Exception as exc:
            if os.environ.get("ASVCTL_DEBUG"):
                raise
            _error(f"internal error ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                   "please report it, and set ASVCTL_DEBUG=1 to see the traceback")
            raise typer.Exit(1) from None
    return wrapper


def _one_torch_thread() -> None:
    """The command line runs one small policy network per step: one torch thread is the fastest (a process setting)."""
    import torch

    torch.set_num_threads(1)


def _metrics_table(title: str, heads: list[tuple[str, str]], rows: list[list[str]]) -> Table:
    """A table whose headers are name over unit (kept whole at 80 columns and when piped)."""
    table = Table(title=Text(title), title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    for i, (name, unit) in enumerate(heads):
        table.add_column(Text(name + ("\n" + unit if unit else "")), justify="left" if i == 0 else "right",
                         overflow="fold", no_wrap=i == 0)  # names are shortened (a legend below), never cut
    for row in rows:
        table.add_row(*(Text(c) for c in row))
    return table


@app.command()
@_one_line_errors
def track(
    controller: str = typer.Option("pid", "--controller", "-c", autocompletion=_complete_controllers,
                                   help=H("pid | excitation | nmpc | nmpc-offset-free | drl | hybrid | a plug-in | "
                                          "package.module:Class; settings as NAME:key=value,... e.g. pid:kp=[1,1,2]")),
    trajectory: str = typer.Option("sinusoid", "--trajectory", "-t", autocompletion=_complete_trajectories,
                                   help=H("sinusoid | c-curve | line | random-sinusoid | package.module:Class; "
                                          "parameters as e.g. sinusoid:amplitude=1.5,wavelength=6")),
    scenario: str = typer.Option("calm", "--scenario", "-s", autocompletion=_complete_scenarios,
                                 help=H("calm | paper | river | FILE.json")),
    seed: int = typer.Option(0, help=H("Seeds disturbances, noise and the controller's randomness.")),
    duration: Optional[float] = typer.Option(None, help=H("Seconds to simulate [s] (default: the trajectory's own).")),
    plant: Optional[Path] = typer.Option(None, help=H("Vessel file of the simulated (true) vessel "
                                                      "(default: the --vessel).")),
    vessel: Optional[Path] = typer.Option(None, help=H("Vessel file (asvctl.vessel/1) of the model the controller "
                                                       "is given (default: the Roboat).")),
    out: Path = typer.Option(Path("out/track.parquet"), "--out", "-o", help=H("Parquet log to write.")),
    nmpc_config: Optional[Path] = typer.Option(None, help=H("JSON file of NMPC settings (horizon, weights, "
                                                            "solver, ...).")),
    horizon: Optional[int] = typer.Option(None, help=H("NMPC horizon in control steps (default: 40, i.e. 4 s).")),
    solver: Optional[Solver] = typer.Option(None, help=H("NMPC solver (default: rti, the real-time iteration split into preparation and feedback).")),
    policy: Optional[Path] = typer.Option(None, help=H("TorchScript policy for --controller drl, or a shipped one "
                                                       "by name: default, paper, simple, robust (default: default).")),
    field_log: bool = typer.Option(False, "--field-log", help=H("Write the log as a boat would: measured states "
                                                                "only, no disturbance columns.")),
    estimator: str = typer.Option("none", autocompletion=_complete_estimators, help=H(EST_HELP)),
) -> None:
    """Run one controller on one reference trajectory in the simulator and log it to Parquet."""
    from .evaluate import track as run_track

    from .checks import outputs_apart

    outputs_apart({"out": out}, {"vessel": vessel, "plant": plant, "policy": policy, "nmpc_config": nmpc_config,
                                 "scenario": scenario,
                                 "plug-in file": plugin_files(controller, estimator, trajectory, vessels=(vessel, plant))})
    solver_name = solver.value if solver is not None else None
    options = _nmpc_options(controller, nmpc_config, horizon, solver_name)
    from .evaluate import takes_policy

    if policy is not None:  # --policy X becomes the controller's policy setting, here, once
        if not takes_policy(controller):
            raise _input_error(f"--policy applies to a controller with a policy setting (drl, hybrid), not "
                               f"'{controller}'")
        if "policy" in parse_spec(controller)[1]:
            raise _input_error(f"{controller} sets policy itself; drop --policy or the setting")
        options["policy"] = str(policy)
    if takes_policy(controller):
        _one_torch_thread()
    command = _command("track", controller=controller, trajectory=trajectory, scenario=scenario, seed=seed,
                       duration=duration, plant=plant, vessel=vessel, out=out, nmpc_config=nmpc_config,
                       horizon=horizon, solver=solver_name, policy=policy, field_log=field_log or None,
                       estimator=None if estimator == "none" else estimator)
    res = run_track(controller, trajectory, scenario=scenario, seed=seed, duration=duration, plant=plant,
                    vessel=vessel, out=out, command=command, field_log=field_log, estimator=estimator,
                    **options)
    m, meta = res.metrics, res.log.meta
    if not res.tracks_reference:  # an excitation run follows no reference: no tracking error to show
        title = f"asvctl track: {controller} ({meta['scenario']['name']}, seed {seed}); follows no reference"
        heads = [("duration", "[s]"), ("E_ave", "[√N]"), ("compute p99", "[ms]")]
        console.print(_metrics_table(title, heads, [[f"{meta['duration']:g}", f"{m.e_ave:.3f}",
                                                     f"{m.compute_p99_s * 1e3:.3f}"]]))
        console.print(f"log written to {out}", markup=False, highlight=False, soft_wrap=True)
        return
    title = f"asvctl track: {controller} on {trajectory} ({meta['scenario']['name']}, seed {seed})"
    heads = [("duration", "[s]"), ("mean error", "[m]"), ("RMSE", "[m]"), ("heading RMSE", "[rad]"),
             ("E_ave", "[√N]"), ("compute p99", "[ms]")]
    console.print(_metrics_table(title, heads, [[f"{meta['duration']:g}", f"{m.mean_error:.4f}", f"{m.rmse:.4f}",
                                                 f"{m.heading_rmse:.4f}", f"{m.e_ave:.3f}",
                                                 f"{m.compute_p99_s * 1e3:.3f}"]]))
    status = res.log.data.get("solver_status")
    if status is not None and (status != "ok").mean() > 0.1:  # the numbers above are then not the solver's
        bad = status[status != "ok"]
        err_console.print(f"warning: {len(bad)} of {len(status)} solver steps were not ok (most often "
                          f"'{bad.value_counts().index[0]}'): the reference may be beyond the vessel, or the settings "
                          "wrong; see the log's solver_status", markup=False, highlight=False, soft_wrap=True)
    console.print(f"log written to {out}", markup=False, highlight=False, soft_wrap=True)


@app.command("import")
@_one_line_errors
def import_(
    source: Path = typer.Argument(..., help=H("A ROS 2 bag (folder, .mcap or .db3), a ROS 1 .bag, or a CSV / Parquet "
                                              "table.")),
    out: Path = typer.Option(..., "--out", "-o", help=H("Field log (Parquet) to write.")),
    odometry: Optional[str] = typer.Option(None, help=H("Bag topic of nav_msgs/msg/Odometry (ENU/FLU, REP 105): "
                                                        "pose and body velocities.")),
    thrust: Optional[str] = typer.Option(None, help=H("Bag topic of std_msgs/msg/Float64MultiArray: four thrusts "
                                                      "[N] in asvctl's thruster order.")),
    gps: Optional[str] = typer.Option(None, help=H("Bag topic of sensor_msgs/msg/NavSatFix, instead of --odometry "
                                                   "(with --imu): positions in a local tangent plane, body "
                                                   "velocities from the pose.")),
    imu: Optional[str] = typer.Option(None, help=H("Bag topic of sensor_msgs/msg/Imu (ENU/FLU) for --gps: heading "
                                                   "and yaw rate.")),
    heading: Optional[str] = typer.Option(None, help=H("Bag topic of std_msgs/msg/Float64 for --gps instead of --imu: "
                                                       "a compass heading [deg] clockwise from north.")),
    mapping: Optional[Path] = typer.Option(None, help=H("A table's mapping file (TOML, YAML or JSON): time column "
                                                        "and unit, column names, units, frames, a PWM/RPM -> N "
                                                        "table (docs/deploy.md).")),
    dt: float = typer.Option(0.1, help=H("Control period of the log [s].")),
    max_gap: float = typer.Option(0.5, help=H("Longest gap interpolated over or a command held across [s]; "
                                              "longer gaps split the log into segments.")),
    start: Optional[float] = typer.Option(None, help=H("Crop: seconds from the recording's first message.")),
    end: Optional[float] = typer.Option(None, help=H("Crop: seconds from the recording's first message.")),
) -> None:
    """A boat's recording to a field log: frames converted, resampled onto the control period (docs/deploy.md)."""
    from .checks import outputs_apart
    from .ingest import import_log

    outputs_apart({"out": out}, {"SOURCE": source, "mapping": mapping})
    command = _command("import", out=out, odometry=odometry, gps=gps, imu=imu, heading=heading, thrust=thrust,
                       mapping=mapping, dt=dt, max_gap=max_gap, start=start, end=end)
    command = command.replace("asvctl import", f"asvctl import {source}", 1)
    res = import_log(source, out, odometry=odometry, thrust=thrust, mapping=mapping, gps=gps, imu=imu,
                     heading=heading, dt=dt, max_gap=max_gap, start=start, end=end, command=command)
    imp = res.meta["imported"]
    dropped = imp["dropped_steps"]
    console.print(f"imported {imp['kind']} {source}: {res.rows} control steps of {dt:g} s in {res.segments} "
                  f"segment{'s' * (res.segments != 1)} ({dropped['state_gap']} steps dropped at state gaps, "
                  f"{dropped['command_gap']} at command gaps); {imp['frames']}", markup=False, highlight=False,
                  soft_wrap=True)
    console.print(f"field log written to {res.path}", markup=False, highlight=False, soft_wrap=True)


@app.command("run")
@_one_line_errors
def run_live_cmd(
    controller: str = typer.Argument(..., autocompletion=_complete_controllers,
                                     help=H("pid | nmpc | nmpc-offset-free | drl | hybrid | a plug-in, with settings "
                                            "as for track.")),
    connect: str = typer.Option(..., help=H("Zenoh endpoint of the vessel (or serve-plant), e.g. "
                                            "tcp/192.168.1.20:7447.")),
    odometry: str = typer.Option("asvctl/odom", help=H("Zenoh key of the odometry (nav_msgs/msg/Odometry, CDR).")),
    thrust: str = typer.Option("asvctl/thrust", help=H("Zenoh key the thrusts go out on (Float64MultiArray, CDR).")),
    trajectory: str = typer.Option("sinusoid", "--trajectory", "-t", autocompletion=_complete_trajectories,
                                   help=H("Reference, as for track; its time starts at the first odometry.")),
    estimator: str = typer.Option("none", autocompletion=_complete_estimators, help=H(EST_HELP)),
    vessel: Optional[Path] = typer.Option(None, help=H("Vessel file of the model the controller is given.")),
    duration: float = typer.Option(60.0, help=H("Seconds of the vessel's odometry to run for [s].")),
    watchdog: float = typer.Option(0.5, help=H("Fail-safe: zero thrust and stop when no odometry came for this "
                                               "long [s].")),
    wait: float = typer.Option(30.0, help=H("How long to wait for the first odometry [s].")),
    policy: Optional[Path] = typer.Option(None, help=H("Policy for drl (a .pt / .pt2 file or a shipped name), as "
                                                       "for track.")),
    out: Path = typer.Option(Path("out/run.parquet"), "--out", "-o", help=H("Field log to write (rows flushed "
                                                                              "to OUT.rows.csv as it runs).")),
) -> None:
    """A controller on a live vessel in real time over Zenoh, with a watchdog and fail-safe (docs/deploy.md)."""
    from .checks import outputs_apart
    from .controllers import make_controller
    from .evaluate import takes_policy
    from .live import events_summary, run_live

    outputs_apart({"out": out}, {"vessel": vessel, "policy": policy})
    options = {}
    if policy is not None:
        if not takes_policy(controller):
            raise _input_error(f"--policy applies to a controller with a policy setting (drl, hybrid), not "
                               f"'{controller}'")
        if "policy" in parse_spec(controller)[1]:
            raise _input_error(f"{controller} sets policy itself; drop --policy or the setting")
        options["policy"] = str(policy)
    if takes_policy(controller):
        _one_torch_thread()
    command = _command("run", connect=connect, odometry=odometry, thrust=thrust, trajectory=trajectory,
                       estimator=estimator, vessel=vessel, duration=duration, watchdog=watchdog, wait=wait,
                       policy=policy, out=out).replace("asvctl run", f"asvctl run {controller}", 1)
    res = run_live(make_controller(controller, **options), connect, trajectory=trajectory, estimator=estimator,
                   vessel=vessel, duration=duration, out=out, watchdog=watchdog, odom_key=odometry,
                   thrust_key=thrust, first_timeout=wait, command=command,
                   say=lambda m: err_console.print(m, markup=False, highlight=False, soft_wrap=True))
    console.print(f"asvctl run {controller}: {res.rows} steps, {res.late_steps} late; events: "
                  f"{events_summary(res.events)}", markup=False, highlight=False, soft_wrap=True)
    console.print(f"log written to {res.path}", markup=False, highlight=False, soft_wrap=True)
    if res.stopped is not None:
        err_console.print(f"fail-safe: {res.stopped}; zero thrust sent", markup=False, highlight=False,
                          soft_wrap=True)
        raise typer.Exit(130 if res.stopped.startswith("interrupted") else 1)


@app.command("serve-plant")
@_one_line_errors
def serve_plant_cmd(
    listen: str = typer.Option(..., help=H("Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447.")),
    odometry: str = typer.Option("asvctl/odom", help=H("Key the odometry goes out on.")),
    thrust: str = typer.Option("asvctl/thrust", help=H("Key the thrusts come in on.")),
    plant: Optional[Path] = typer.Option(None, help=H("Vessel file of the simulated vessel (default: the Roboat).")),
    scenario: str = typer.Option("calm", "--scenario", "-s", autocompletion=_complete_scenarios,
                                 help=H("calm | paper | river | FILE.json")),
    seed: int = typer.Option(0, help=H("Seeds disturbances, noise and the message drops.")),
    trajectory: str = typer.Option("sinusoid", "--trajectory", "-t", autocompletion=_complete_trajectories,
                                   help=H("The vessel starts at rest on this trajectory's start.")),
    duration: float = typer.Option(60.0, help=H("Seconds of plant time to serve [s].")),
    drop: float = typer.Option(0.0, help=H("Share of messages lost in each direction.")),
    latency: float = typer.Option(0.0, help=H("Delay added to every incoming command [s].")),
    wait: float = typer.Option(30.0, help=H("How long to wait for the first command [s].")),
) -> None:
    """The simulator as a vessel on Zenoh, in real time: software in the loop for `asvctl run`."""
    from .live import serve_plant
    from .model import load_vessel

    def warn(message: str) -> None:
        err_console.print(f"warning: {message}", markup=False, highlight=False, soft_wrap=True)

    stats = serve_plant(listen, plant=load_vessel(plant) if plant is not None else None, scenario=scenario,
                        seed=seed, trajectory=trajectory, duration=duration, drop=drop, latency=latency,
                        odom_key=odometry, thrust_key=thrust, wait=wait, warn=warn)
    console.print(f"served {stats['steps']} steps (after {stats['held']} held at the start, waiting for the first "
                  f"command): {stats['published']} odometry messages sent "
                  f"({stats['dropped_out']} dropped), {stats['received']} commands received "
                  f"({stats['dropped_in']} dropped)", markup=False, highlight=False, soft_wrap=True)


@app.command()
@_one_line_errors
def identify(
    logs: list[Path] = typer.Argument(..., help=H("Parquet logs with t, u, v, r, f1..f4 "
                                                  "(current_u/current_v used if present).")),
    out: Path = typer.Option(Path("vessel.json"), "--out", "-o", help=H("Vessel file to write.")),
    a: float = typer.Option(0.45, help=H("Lever arm of the left/right thrusters [m].")),
    b: float = typer.Option(0.90, help=H("Lever arm of the bow/stern thrusters [m].")),
    f_max: float = typer.Option(6.0, "--f-max", help=H("Thrust limit written into the vessel file [N].")),
    method: Method = typer.Option(Method.simulation, help=H("equation error only, or equation error then "
                                                            "simulation error.")),
    validation_fraction: float = typer.Option(0.2, help=H("Share of each file (its end) held out for validation, in (0, 0.9); the structure is chosen on it.")),
    model: IdModel = typer.Option(IdModel.auto, help=H("Drag model: linear, quadratic (adds dq11..dq33), or auto "
                                                       "(quadratic when significant and better on held-out data).")),
    bias: bool = typer.Option(True, "--bias/--no-bias", help=H("Estimate a body-frame bias force per segment "
                                                               "(wind, waves, an unlogged current).")),
    max_delay: int = typer.Option(4, help=H("Largest input delay tried, in control steps.")),
    measured: Measured = typer.Option(Measured.auto, help=H("Use u_meas, v_meas, r_meas where a log has them "
                                                            "(auto), require them (yes), or ignore them (no).")),
    lag: Lag = typer.Option(Lag.auto, help=H("First-order thrust lag: auto (kept when it predicts held-out data "
                                             "better), yes, or no.")),
    actuator: bool = typer.Option(True, "--actuator/--no-actuator", help=H("Identify the actuator (lag with the "
                                                                           "delay, dead band); --no-actuator "
                                                                           "assumes ideal thrusters (faster).")),
    target_width: float = typer.Option(0.1, help=H("Relative half-width of the 95 % intervals to size the log for: "
                                                   "identify says how long a log each parameter needs.")),
    residual: Residual = typer.Option(Residual.none, help=H("mlp: learn the force the grey-box model lacks (a "
                                                            "small network of u_r, v_r, r), kept only when it "
                                                            "lowers the held-out multi-step error; written "
                                                            "beside the vessel file as NAME.residual.json.")),
) -> None:
    """Least-squares fit of M and D (and what else the logs support) from logs, written to a vessel file.

    The actuator too: input delay, thrust lag, dead band and reverse efficiency, each estimated with an
    interval or reported as not identifiable from these logs (docs/identification.md).
    """
    from . import checks
    from .identify import THETA_NAMES, identify as run_identify
    from .model import save_vessel

    checks.output_file(out)
    checks.outputs_apart({"out": out}, {"LOG": list(logs)})
    res = run_identify(logs, a=a, b=b, f_max=f_max, method=method.value, validation_fraction=validation_fraction,
                       model=model.value, bias=bias, max_delay=max_delay, measured=measured.value, lag=lag.value,
                       actuator=actuator, target_width=target_width, residual=residual.value)
    side = out.with_name(out.name.removesuffix(".json") + ".residual.json")
    if res.params.residual is not None:  # its file first: the vessel file names it
        from .fileio import atomic_write_text

        res.params.residual.path = str(side)
        atomic_write_text(side, res.params.residual.to_json())
    save_vessel(out, res.params, res.to_dict())
    if res.params.residual is None and side.is_file():  # an earlier run's network, which this vessel file does not name
        side.unlink()
        console.print(f"note: removed {side}, an earlier identification's residual model (this one keeps none)",
                      markup=False, highlight=False)
    lagged = res.actuator.get("thrust_lag", {}).get("status") == "estimated"
    title = (f"asvctl identify ({method.value}, {res.model} drag, delay {res.delay_steps} steps"
             f"{', thrust lag' if lagged else ''}): "
             f"{sum(f['rows'] for f in res.files)} rows from {len(res.files)} file(s)")
    rows = [[name, f"{est:.4g}", f"{se:.2g}", f"{eq:.4g}"]
            for name, est, se, eq in zip(THETA_NAMES, res.theta, res.stderr, res.theta_equation)]
    rows += [[name, f"{est:.4g}", f"{se:.2g}", ""] for name, (est, se) in res.extra.items()]
    console.print(_metrics_table(title, [("parameter", ""), ("estimate", ""), ("std. error", ""),
                                         ("equation error", "")], rows))
    for name, rec in res.actuator.items():
        console.print(f"actuator: {_actuator_line(name, rec)}", markup=False, highlight=False, soft_wrap=True)
    short = {k: v for k, v in res.log_needed.items() if not v["enough"]}
    logged = sum(f["rows"] for f in res.files) * (1 - validation_fraction) / 10.0
    if short:
        parts = sorted(short.items(), key=lambda kv: kv[1]["seconds_needed"])
        console.print(f"log length for 95 % intervals within ±{100 * target_width:g} % (these logs: "
                      f"{logged / 60:.0f} min of estimation data): "
                      + ", ".join(f"{k} now ±{100 * v['relative_half_width']:.0f} %, needs {v['seconds_needed'] / 60:.0f} min"
                                  for k, v in parts), markup=False, highlight=False, soft_wrap=True)
    else:
        console.print(f"log length: every 95 % interval is within ±{100 * target_width:g} % already", markup=False,
                      highlight=False)
    console.print("held-out NRMSE  " + "  ".join(f"{k} {v:.3f}" for k, v in res.nrmse.items())
                  + f"   condition number {res.condition_number:.3g}", markup=False, highlight=False)
    if res.nrmse_after_noise:
        console.print("held-out NRMSE after the measurement noise  "
                      + "  ".join(f"{k} {v:.3f}" for k, v in res.nrmse_after_noise.items()), markup=False,
                      highlight=False)
    for note in res.notes:
        if note.startswith("warning:"):
            err_console.print(note, style="yellow", markup=False, highlight=False, soft_wrap=True)
        else:
            console.print(f"note: {note}", markup=False, highlight=False)
    if res.params.residual is not None:
        console.print(f"residual model written to {res.params.residual.path}", markup=False, highlight=False)
    console.print(f"vessel file written to {out}", markup=False, highlight=False)


def _actuator_line(name: str, rec: dict) -> str:
    """One actuator effect of an identification as a line: its value and interval, or why it has none."""
    unit = f" {rec['unit']}" if rec.get("unit") else ""
    if rec["status"] == "estimated":
        lo_hi = rec.get("interval_95")
        shown = f"{rec['estimate']:.4g}{unit}" + (f" (95 % [{lo_hi[0]:.3g}, {lo_hi[1]:.3g}])" if lo_hi else "")
        return f"{name} {shown}" + (f"; {rec['reason']}" if rec.get("reason") else "")
    return f"{name} {rec['status']}" + (f": {rec['reason']}" if rec.get("reason") else "")


@app.command()
@_one_line_errors
def train(
    ctx: typer.Context,
    episodes: int = typer.Option(3000, help=H("Training episodes (the paper: about 3000); with --resume, "
                                              "further episodes.")),
    algo: Algo = typer.Option(Algo.ddpg, help=H("Algorithm (stable-baselines3); DDPG is the paper's.")),
    reward: Reward = typer.Option(Reward.paper, help=H("paper (five terms) or simple (position + heading, "
                                                        "the ablation).")),
    scenario: str = typer.Option("paper", autocompletion=_complete_scenarios,
                                 help=H("Training disturbances: calm | paper | river | FILE.json.")),
    vessel: Optional[Path] = typer.Option(None, help=H("Vessel file of the model the training episodes simulate "
                                                       "(default: the Roboat).")),
    plant: Optional[Path] = typer.Option(None, help=H("Vessel file the held-out evaluations simulate; they pick "
                                                      "the best policy (default: the --vessel).")),
    seed: int = typer.Option(0, help=H("Seeds the environment, exploration noise and networks.")),
    obs_noise: Optional[float] = typer.Option(None, help=H("Training measurement-noise std on all six state "
                                                           "components (default: the scenario's).")),
    batch_size: int = typer.Option(64, help=H("Minibatch size.")),
    train_freq: int = typer.Option(4, help=H("Environment steps (with --n-envs above 1: steps of the batch) "
                                             "between two rounds of gradient steps (the paper's: 1).")),
    gradient_steps: int = typer.Option(1, help=H("Gradient steps per round (after every --train-freq steps).")),
    n_envs: int = typer.Option(1, help=H("Episodes run at once on one batched simulator, 1-1024 (fixed for a run). "
                                         "--train-freq then counts steps of the batch: --n-envs 8 --train-freq 1 "
                                         "was the fastest to quality (docs/speed.md). Above 1: no --randomize, "
                                         "--estimator, --base or plug-in plant effects yet.")),
    fused_adam: bool = typer.Option(True, help=H("torch's fused Adam kernel (same algorithm, faster).")),
    eval_every: int = typer.Option(100, help=H("Evaluate (and checkpoint) every this many episodes.")),
    threads: int = typer.Option(2, help=H("torch threads of the training process.")),
    randomize: Optional[str] = typer.Option(None, help=H("Domain randomisation: a spec file (JSON: scale and set "
                                                         "ranges per parameter) or identified:K (K standard errors "
                                                         "of the --vessel file's identification).")),
    time_budget: Optional[float] = typer.Option(None, help=H("Stop cleanly after this many minutes [min] "
                                                             "(evaluate, checkpoint, export).")),
    until_plateau: bool = typer.Option(False, "--until-plateau", help=H("Also stop cleanly once the held-out error "
                                                                        "has stopped falling (the slope of the last 8 "
                                                                        "evaluations, its 95 % interval not below 0).")),
    max_steps: Optional[int] = typer.Option(None, help=H("Stop after this many environment steps in all, over "
                                                         "every row of a batch (rounded up to a whole batch step; "
                                                         "a step budget, e.g. to match another run).")),
    estimator: str = typer.Option("none", autocompletion=_complete_estimators, help=H("State estimator the policy sees the "
                                                                       "vessel through, in training and "
                                                                       "evaluation: none | ekf.")),
    reward_weights: Optional[str] = typer.Option(None, help=H("Reward constants to override, as JSON: "
                                                              "'{\"k4\": 0.33, \"l4\": 1.0}' (mu, k1-k5, l1-l5).")),
    energy_norm: EnergyNorm = typer.Option(EnergyNorm.l2, help=H("The reward's energy term over the sum of "
                                                                 "f_i^2 (l2, the paper's) or of |f_i| (l1, "
                                                                 "the sum E_ave averages).")),
    select: str = typer.Option("error", help=H("Which evaluated policy becomes policy.pt: error (the lowest "
                                               "held-out mean error) or vs:CONTROLLER, e.g. vs:nmpc (the one "
                                               "that beats it on both error and E_ave by the widest margin).")),
    base: Optional[str] = typer.Option(None, help=H("Train a hybrid policy: a learned correction added to this "
                                                    "controller's thrusts (e.g. nmpc-offset-free) inside the loop; "
                                                    "run it with the hybrid controller (docs/hybrid.md).")),
    base_scale: float = typer.Option(0.5, help=H("A hybrid's largest correction, as a share of f_max.")),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help=H("Run folder (default: runs/<reward>-seed<seed>, "
                                                                   "runs/<algo>-<reward>-seed<seed> for td3/sac).")),
    resume: Optional[Path] = typer.Option(None, help=H("Continue the run in this folder for --episodes more "
                                                       "episodes.")),
    force: bool = typer.Option(False, "--force", help=H("Replace an existing run folder (its files are deleted).")),
    config: Optional[Path] = typer.Option(None, "--config", help=H("Training settings file (TOML, YAML or JSON: any "
                                                                  "TrainConfig field, e.g. learning_rate, net); "
                                                                  "options typed here override it.")),
) -> None:
    """Train a tracking policy (DDPG by default) and export it as TorchScript (run folder: config, curve, policies)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .rl.train import TrainConfig, check_run_folder, train as run_train, trend_text

    from .randomize import load_randomization

    from .rl.train import RESUME_FREE

    spec = load_randomization(randomize, vessel)
    asked = {"randomize": spec.to_dict() if spec is not None else None,"algo": algo.value, "reward": reward.value, "scenario": scenario, "vessel": str(vessel) if vessel else None,
             "plant": str(plant) if plant else None, "seed": seed, "obs_noise": obs_noise, "batch_size": batch_size,
             "eval_every": eval_every, "estimator": estimator,
             "reward_weights": _json_option("reward-weights", reward_weights), "train_freq": train_freq,
             "gradient_steps": gradient_steps, "n_envs": n_envs, "fused_adam": fused_adam, "select": select,
             "energy_norm": energy_norm.value, "base": base, "base_scale": base_scale}
    if resume is not None:
        from dataclasses import replace

        if out is not None or force or config is not None:
            raise _input_error("--resume continues the run in its own folder with its own config.json; drop --out, "
                               "--force and --config")
        if Path(resume).exists() and not Path(resume).is_dir():
            raise _input_error(f"--resume {resume} is a file; give the run folder written by `asvctl train`")
        check_run_folder(resume, resume=True, force=False)
        from .folders import read_run_config

        try:
            cfg = TrainConfig.from_run(read_run_config(resume))
        except (OSError, ValueError, TypeError) as exc:
            raise _input_error(f"--resume {resume}: config.json is not a valid run config ({exc})") from None
        # what was typed must agree with the run (the rest of a resume's rule: train() checks it, RESUME_FREE)
        given = {n for n in asked if n not in RESUME_FREE and ctx.get_parameter_source(n).name == "COMMANDLINE"}
        clash = [n for n in sorted(given) if asked[n] != getattr(cfg, n)]
        if clash:
            n = clash[0]
            shown = randomize if n == "randomize" else asked[n]
            raise _input_error(f"--{n.replace('_', '-')} {shown} contradicts the run being resumed "
                               f"({n} = {getattr(cfg, n)}); drop it, or start a new run with --out")
        cfg = replace(cfg, episodes=episodes, threads=threads, time_budget=time_budget, until_plateau=until_plateau,
                      max_steps=max_steps if max_steps is not None else cfg.max_steps)
        run_dir = resume
    else:
        asked.update(episodes=episodes, threads=threads, time_budget=time_budget, max_steps=max_steps,
                     until_plateau=until_plateau)
        if config is not None:  # the file, then what was typed over it
            typed = {n for n in asked if ctx.get_parameter_source(n).name == "COMMANDLINE"}
            asked = {**_train_config_file(config), **{n: v for n, v in asked.items() if n in typed}}
        if config is not None:
            from .errors import InputError

            try:
                cfg = TrainConfig.from_dict(asked)
            except InputError as exc:
                # a typed option that is wrong on its own is its own error; else it is the file's key
                own = {n: v for n, v in asked.items() if n in typed}
                if "base_scale" in own:  # it goes with the base, typed or the file's
                    own["base"] = asked.get("base")
                TrainConfig.from_dict(own)
                raise InputError(f"--config {config}: {exc}") from None
        else:
            cfg = TrainConfig(**asked)
        name = (f"{cfg.reward}-seed{cfg.seed}" if cfg.algo == "ddpg"
                else f"{cfg.algo}-{cfg.reward}-seed{cfg.seed}")
        run_dir = out or Path("runs") / name
        from .checks import outputs_apart

        outputs_apart({"out": run_dir}, {"vessel": vessel, "plant": plant, "scenario": scenario, "config": config,
                                         "randomize": randomize,
                                         "plug-in file": plugin_files(cfg.estimator, cfg.select[3:] if cfg.select !=
                                                                 "error" else None, vessels=(cfg.vessel, cfg.plant))})
        check_run_folder(run_dir, resume=False, force=force)
    from .disturbances import load_scenario
    from .model import load_vessel

    load_scenario(cfg.scenario), load_vessel(cfg.vessel), load_vessel(cfg.plant)  # fail fast on bad names/files
    command = _command("train", config=config, episodes=episodes if resume else cfg.episodes, algo=cfg.algo, reward=cfg.reward, scenario=cfg.scenario,
                       vessel=cfg.vessel, plant=cfg.plant, seed=cfg.seed, obs_noise=cfg.obs_noise,
                       batch_size=cfg.batch_size, train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
                       n_envs=None if cfg.n_envs == 1 else cfg.n_envs, no_fused_adam=not cfg.fused_adam,
                       eval_every=cfg.eval_every, threads=cfg.threads,
                       randomize=randomize, time_budget=time_budget if resume else cfg.time_budget,
                       until_plateau=cfg.until_plateau or None,
                       max_steps=max_steps if resume else cfg.max_steps,
                       estimator=None if cfg.estimator == "none" else cfg.estimator,
                       reward_weights=f"'{reward_weights}'" if reward_weights else None,
                       energy_norm=None if cfg.energy_norm == "l2" else cfg.energy_norm,
                       select=None if cfg.select == "error" else cfg.select,
                       base=cfg.base, base_scale=cfg.base_scale if cfg.base else None,
                       out=None if resume else run_dir, resume=resume)
    live = console.is_terminal
    first = None if resume is None else cfg.episodes  # episodes of this session, counted from the run's start
    budget_s = 60.0 * cfg.time_budget if cfg.time_budget is not None else None
    with Progress(TextColumn("[bold]train[/]"), BarColumn(), TextColumn("{task.percentage:>3.0f} %"),
                  TextColumn("{task.fields[info]}", markup=False), TimeElapsedColumn(), console=console,
                  disable=not live) as bar:
        task = bar.add_task("train", total=1.0, info="")
        window: list[float] = []
        last_eval = [float("nan")]
        started = [None, time.time()]

        def progress(row: dict) -> None:
            if started[0] is None:
                started[0] = row["episode"] - 1
            done = row["episode"] - started[0]
            window.append(row["return"])
            del window[:-20]
            evaluated = row["eval_mean_error"] == row["eval_mean_error"]
            if evaluated:
                last_eval[0] = row["eval_mean_error"]
            # progress against whichever budget binds: the episodes, or the time budget
            share = done / cfg.episodes if first is None else done / max(first, 1)
            budget = f"{done}/{cfg.episodes if first is None else first} episodes"
            if budget_s is not None:
                used = time.time() - started[1]
                if used / budget_s > share:
                    share, budget = used / budget_s, f"{used / 60:.1f}/{budget_s / 60:g} min"
            info = (f"{budget}  steps {row['steps']}  mean return {sum(window) / len(window):.1f}  "
                    f"eval error {last_eval[0]:.3f} m")
            bar.update(task, completed=min(share, 1.0), info=info)
            if not live and evaluated:  # piped: one line per evaluation, with the held-out curve's trend
                err_console.print(f"episode {row['episode']}: {info}; {trend_text(row.get('trend'))}", markup=False,
                                  highlight=False, soft_wrap=True)

        res = run_train(cfg, run_dir, resume=resume is not None, force=force, command=command, progress=progress)
    state = ("interrupted, checkpoint saved" if res.interrupted
             else f"time budget of {time_budget:g} min reached" if res.time_budget_hit
             else "the held-out error stopped falling (--until-plateau)" if res.plateau_hit else "done")
    chosen = (f"chosen policy's eval error {res.best_eval_error:.4f} m" if math.isfinite(res.best_eval_error)
              else "no evaluation yet: the policy is the last network")
    console.print(f"{state}: {res.episodes} episodes, {res.steps} steps, {res.wall_s:.0f} s; {chosen}; "
                  f"policy {res.run_dir / 'policy.pt'}", markup=False, soft_wrap=True)
    console.print(trend_text(res.trend) + ("" if res.trend is None or not res.trend["improving"] else
                                           "; train longer (--resume RUN --episodes N) or use --until-plateau"),
                  markup=False, soft_wrap=True)
    if res.interrupted:
        console.print(f"continue with: asvctl train --resume {res.run_dir} --episodes N", markup=False)
        raise typer.Exit(130)  # a checkpoint is kept; the exit says the run did not finish


@app.command(cls=ListOptionsCommand)
@_one_line_errors
def compare(
    controllers: list[str] = typer.Argument(..., autocompletion=_complete_controllers,
                                            help=H("Controllers to compare: drl, nmpc, nmpc-offset-free, pid, a "
                                                   "plug-in or package.module:Class (settings as NAME:key=value).")),
    trajectory: list[str] = typer.Option(["sinusoid"], "--trajectory", "-t", autocompletion=_complete_trajectories,
                                         help=H("One or more of sinusoid | c-curve | line | random-sinusoid | "
                                                "package.module:Class; parameters as e.g. sinusoid:amplitude=1.5. "
                                                "Several: one compare folder each under --out.")),
    scenario: str = typer.Option("paper", "--scenario", "-s", autocompletion=_complete_scenarios,
                                 help=H("calm | paper | river | FILE.json")),
    repeats: int = typer.Option(3, help=H("Repeats; each repeat draws one disturbance/noise realisation for all "
                                          "controllers.")),
    seed: int = typer.Option(0, help=H("Base seed of the repeats.")),
    policy: Optional[list[Path]] = typer.Option(None, help=H("TorchScript policy for drl, or a shipped one by "
                                                             "name: default, paper, simple, robust (default: default). "
                                                             "Several, run folders or a sweep folder: one drl "
                                                             "controller each, pooled as training seeds.")),
    plant: Optional[Path] = typer.Option(None, help=H("Vessel file of the simulated (true) vessel "
                                                      "(default: the --vessel).")),
    vessel: Optional[Path] = typer.Option(None, help=H("Vessel file of the model the controllers are given "
                                                       "(default: the Roboat).")),
    duration: Optional[float] = typer.Option(None, help=H("Seconds per run [s] (default: the trajectory's own).")),
    out: Path = typer.Option(Path("out/compare"), "--out", "-o", help=H("Folder for logs, summary and settings.")),
    force: bool = typer.Option(False, "--force", help=H("Replace an existing compare folder once the new one is "
                                                        "complete.")),
    estimator: str = typer.Option("none", autocompletion=_complete_estimators, help=H(EST_HELP + " The same for every "
                                                                                  "controller.")),
    criterion: str = typer.Option("mean_error", help=H("What the verdict ranks by, lower is better: "
                                                       + ", ".join(CRITERIA) + ".")),
) -> None:
    """Run controllers side by side on one trajectory with the same disturbances; tabulate the metrics and say
    which to deploy."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from .evaluate import CompareInterrupted, compare as run_compare, compare_many, takes_policy

    if any(takes_policy(c) for c in controllers):
        _one_torch_thread()
    policies = None if not policy else [str(p) for p in policy]
    from .checks import outputs_apart

    outputs_apart({"out": out}, {"policy": policies, "vessel": vessel, "plant": plant, "scenario": scenario,
                                 "plug-in file": plugin_files(*controllers, *trajectory, estimator, vessels=(vessel, plant))})
    command = _command("compare " + " ".join(controllers), trajectory=" ".join(trajectory), scenario=scenario,
                       repeats=repeats, seed=seed, policy=" ".join(policies) if policies else None, plant=plant,
                       vessel=vessel, duration=duration, out=out, force=force or None,
                       estimator=None if estimator == "none" else estimator,
                       criterion=None if criterion == "mean_error" else criterion)
    from .experiment import SELECTION_SEED_BASE

    if seed >= SELECTION_SEED_BASE:
        import warnings

        from .errors import AsvctlWarning

        warnings.warn(f"--seed {seed} is a selection seed (from {SELECTION_SEED_BASE}: the sweep's evaluation and "
                      "tune choose on these repeats); the report flags it: report with a seed below "
                      f"{SELECTION_SEED_BASE}", AsvctlWarning, stacklevel=1)
    live = console.is_terminal
    several = len(trajectory) > 1
    try:
        with Progress(TextColumn("compare"), BarColumn(), MofNCompleteColumn(), TextColumn("runs"),
                      TextColumn("{task.fields[info]}", markup=False), TimeElapsedColumn(), console=console,
                      disable=not live) as bar:
            task = bar.add_task("compare", total=None, info="")

            def progress(row: dict) -> None:
                info = f"{row['controller']} repeat {row['repeat']}: mean error {row['mean_error']:.4f} m"
                done, total = row["done"], row["total"]
                if "trajectory_index" in row:  # several trajectories: count over all of them
                    info = f"{row['trajectory']}: {info}"
                    done, total = row["trajectory_index"] * total + done, row["trajectories"] * total
                bar.update(task, completed=done, total=total, info=info)
                if not live:  # piped: one line per finished run, on stderr
                    err_console.print(f"[{done}/{total}] {info}", markup=False, highlight=False, soft_wrap=True)

            options = dict(scenario=scenario, repeats=repeats, seed=seed, policy=policies, plant=plant, vessel=vessel,
                           duration=duration, force=force, progress=progress, command=command,
                           estimator=estimator, criterion=criterion)
            if several:
                many = compare_many(controllers, trajectory, out_dir=out, **options)
                results = list(many.results.items())
            else:
                results = [(trajectory[0], run_compare(controllers, trajectory[0], out_dir=out, **options))]
    except CompareInterrupted as exc:
        why = exc.args[0] if exc.args else "interrupted before the first repeat finished: nothing kept"
        err_console.print(f"{why}, {out} left as it was", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(130) from None
    for name, res in results:
        _print_compare(res, name, repeats, res.out_dir)
    if several:
        console.print(f"one compare folder per trajectory under {out} (summary.csv: all of them)", markup=False)
    if any(res.interrupted for _, res in results):
        raise typer.Exit(130)  # the finished repeats are kept; the exit says the run did not finish


def _print_compare(res, trajectory: str, repeats: int, out) -> None:
    """The metrics table, the intervals, the failures and the verdict of one compare."""
    first = res.summary.iloc[0]
    cols = [("mean error", "[m]", "mean_error", "{:.4f}", 1.0), ("RMSE", "[m]", "rmse", "{:.4f}", 1.0),
            ("heading RMSE", "[rad]", "heading_rmse", "{:.4f}", 1.0),
            ("mean thrust", "[N]", "mean_thrust", "{:.3f}", 1.0), ("E_ave", "[√N]", "e_ave", "{:.3f}", 1.0),
            ("thrust rate", "[N/step]", "thrust_rate", "{:.3f}", 1.0), ("power", "[N^1.5]", "power", "{:.2f}", 1.0)]
    short = _short_names(list(res.summary["controller"]))
    rows = []
    for _, row in res.summary.iterrows():
        cells = [short[row["controller"]]]
        for _, _, key, fmt, scale in cols:
            cells.append(f"{fmt.format(row[key] * scale)}\n{_ratio(row[key], first[key])}" if key in row else "-")
        rows.append(cells)
    n = res.repeats_done
    title = (f"asvctl compare on {trajectory} ({res.settings['scenario']['name']}, {n} repeat{'s' * (n != 1)}); "
             f"second line: ratio to {short[first['controller']]}")
    console.print(_metrics_table(title, [("controller", "")] + [(n, u) for n, u, *_ in cols], rows))
    legend = [f"  {k} = {name}" for name, k in short.items() if k != name]
    if legend:
        console.print("controllers:\n" + "\n".join(legend), markup=False, highlight=False, soft_wrap=True)
    if res.repeats_done >= 2:
        console.print(_interval_lines(res), markup=False, highlight=False)
    runs = res.runs.groupby("controller", sort=False)
    failures = [[short.get(name, name), f"{g['max_error'].max():.3f}", f"{100 * g['frac_beyond_half_m'].mean():.1f}",
                 f"{int(g['left_corridor'].sum())}/{len(g)}",
                 f"{int(g['chatter'].sum())}/{len(g)}" if "chatter" in g else "-",
                 f"{1e3 * g['compute_median_s'].mean():.3f}", f"{1e3 * g['compute_p99_s'].mean():.3f}"]
                for name, g in runs]
    console.print(_metrics_table("failures and compute", [("controller", ""), ("worst max error", "[m]"),
                                                          ("beyond 0.5 m", "[%]"), ("left 1 m corridor", "[runs]"),
                                                          ("thrust chatter", "[runs]"), ("compute median", "[ms]"),
                                                          ("compute p99", "[ms]")], failures))
    console.print("compute: each run's median and 99th percentile, mean over the repeats (as summary.csv)",
                  markup=False, highlight=False)
    if res.verdict:
        console.print(res.verdict.text(short), markup=False, highlight=False)
    if res.interrupted:
        console.print(f"interrupted: kept the {res.repeats_done} of {repeats} repeats that finished for every "
                      f"controller in {out} (summary over those)", markup=False)
    else:
        console.print(f"logs, summary.parquet/csv and settings.json in {out}", markup=False)


sweep_app = typer.Typer(no_args_is_help=True, rich_markup_mode="rich",
                        help="Grids of runs on Ray (local by default, a cluster with --address).")
app.add_typer(sweep_app, name="sweep")


@sweep_app.command("train", cls=ListOptionsCommand)
@_one_line_errors
def sweep_train(
    config: Optional[Path] = typer.Option(None, "--config", help=H("Sweep file (TOML, YAML or JSON: [train], [grid], "
                                                                  "[evaluate]); the options below add to it.")),
    seeds: Optional[list[str]] = typer.Option(None, help=H("Training seeds: 0-4, 0,2,7 or several values.")),
    reward: Optional[list[Reward]] = typer.Option(None, help=H("Rewards to sweep: paper simple.")),
    scenario: Optional[list[str]] = typer.Option(None, autocompletion=_complete_scenarios,
                                                 help=H("Training scenarios to sweep: calm paper river FILE.json.")),
    randomize: Optional[list[str]] = typer.Option(None, help=H("Randomisation specs to sweep (files, identified:K, "
                                                               "or none).")),
    algo: Optional[list[Algo]] = typer.Option(None, help=H("Algorithms to sweep: ddpg td3 sac.")),
    set_: Optional[list[str]] = typer.Option(None, "--set", help=H("Any TrainConfig field: FIELD=V (fixed) or "
                                                                   "FIELD=V1,V2 (an axis); values as JSON.")),
    episodes: Optional[int] = typer.Option(None, help=H("Training episodes of every run.")),
    eval_every: Optional[int] = typer.Option(None, help=H("Evaluate (and checkpoint) every this many episodes.")),
    trajectory: Optional[list[str]] = typer.Option(None, "--trajectory", "-t", autocompletion=_complete_trajectories,
                                                   help=H("Trajectories every policy is compared on "
                                                          "(default: sinusoid).")),
    eval_plant: Optional[list[Path]] = typer.Option(None, help=H("Vessel files the comparisons simulate "
                                                                 "(default: the Roboat).")),
    eval_scenario: Optional[str] = typer.Option(None, help=H("Disturbances of the comparisons (default: paper).")),
    baseline: Optional[list[str]] = typer.Option(None, help=H("Controllers compared beside the policies "
                                                              "(default: nmpc; none for none).")),
    repeats: Optional[int] = typer.Option(None, help=H("Repeats of each comparison (default: 3).")),
    eval_seed: Optional[int] = typer.Option(None, help=H("Base seed of the comparisons' repeats (default: 1000001, "
                                                         "a selection seed: never the reports' repeats).")),
    duration: Optional[float] = typer.Option(None, help=H("Seconds per comparison run [s] (default: the "
                                                          "trajectory's own).")),
    estimator: Optional[list[str]] = typer.Option(None, autocompletion=_complete_estimators, help=H("Estimators to train with (an axis): "
                                                                         "none ekf.")),
    eval_estimator: Optional[str] = typer.Option(None, autocompletion=_complete_estimators, help=H("Estimator of the comparisons, the same "
                                                                        "for every controller (default: none).")),
    out: Path = typer.Option(..., "--out", "-o", help=H("Sweep folder (rerun the same command to continue it).")),
    address: Optional[str] = typer.Option(None, help=H("Ray cluster to join (HOST:PORT, ray://HOST:PORT or auto); "
                                                       "default: a local Ray on this machine.")),
    cpus: Optional[int] = typer.Option(None, help=H("CPUs of the local Ray (default: all cores): runs in "
                                                    "parallel.")),
    force: bool = typer.Option(False, "--force", help=H("Delete the sweep folder and start over.")),
) -> None:
    """Train a grid of runs (seeds x rewards x scenarios x any setting) on Ray, then compare every policy."""
    import json as _json
    import shlex

    from rich.progress import Progress, TextColumn, TimeElapsedColumn

    from .sweep import SweepSpec, parse_seeds, sweep

    spec = SweepSpec.from_file(config) if config is not None else SweepSpec()
    base, grid, ev = dict(spec.base), dict(spec.grid), dict(spec.evaluation.__dict__)
    if seeds is not None:
        grid["seed"] = parse_seeds(seeds)
    for name, values in (("reward", reward), ("scenario", scenario), ("algo", algo), ("estimator", estimator)):
        if values:
            grid[name] = [v.value if isinstance(v, Enum) else v for v in values]
    if randomize:
        grid["randomize"] = list(randomize)
    for item in set_ or []:
        key, eq, text = item.partition("=")
        if not eq or not key:
            raise _input_error(f"--set {item}: write FIELD=VALUE or FIELD=V1,V2")
        values = [parse_value(v) for v in split_top_level(text, keep_empty=True)]
        if len(values) == 1:
            base[key] = values[0]
        else:
            grid[key] = values
    for key, value in (("episodes", episodes), ("eval_every", eval_every)):
        if value is not None:
            base[key] = value
    for key, value in (("trajectories", tuple(trajectory) if trajectory else None),
                       ("plants", tuple(str(p) for p in eval_plant) if eval_plant else None),
                       ("scenario", eval_scenario), ("repeats", repeats), ("seed", eval_seed),
                       ("duration", duration), ("estimator", eval_estimator),
                       ("baselines", tuple(b for b in baseline if b != "none") if baseline else None)):
        if value is not None:
            ev[key] = value
    from .sweep import Evaluation

    spec = SweepSpec(base, grid, Evaluation(**ev))
    given = sys.argv[3:] if sys.argv[1:3] == ["sweep", "train"] else []  # as typed; from a library call: the spec
    command = ("asvctl sweep train " + " ".join(shlex.quote(a) for a in given) if given
               else "asvctl sweep train  # spec: " + _json.dumps(spec.to_dict()))
    live = console.is_terminal
    last = [""]
    with Progress(TextColumn("[bold]sweep[/]"), TextColumn("{task.fields[info]}", markup=False), TimeElapsedColumn(),
                  console=console, disable=not live) as bar:
        task = bar.add_task("sweep", info="starting Ray")

        def progress(p: dict) -> None:
            eta = f"ETA {p['eta_s'] / 60:.0f} min" if p.get("eta_s") else "ETA -"
            info = (f"{p['phase']}: {p['done']}/{p['total']} runs done, {p['running']} running, {p['queued']} queued, "
                    f"{p['failed']} failed; {eta}")
            bar.update(task, info=info)
            if not live and info != last[0]:
                err_console.print(info, markup=False, highlight=False, soft_wrap=True)
            last[0] = info

        from .checks import outputs_apart

        files = [v for k in ("vessel", "plant", "scenario", "randomize") for v in
                 [spec.base.get(k), *spec.grid.get(k, [])] if isinstance(v, str)]
        outputs_apart({"out": out}, {"config": config, "a file of the sweep": files,
                                     "eval-plant": list(spec.evaluation.plants or []),
                                     "plug-in file": plugin_files(*spec.evaluation.baselines, spec.evaluation.estimator,
                                                                  *spec.evaluation.trajectories,
                                                                  *[v for k in ("estimator", "select") for v in
                                                                    [spec.base.get(k), *spec.grid.get(k, [])]
                                                                    if isinstance(v, str)],
                                                                  vessels=files)})
        res = sweep(spec, out, address=address, cpus=cpus, force=force, progress=progress, command=command)
    runs = res.runs
    console.print(f"{int((runs.state == 'done').sum())}/{len(runs)} runs done, {len(res.failed)} failed "
                  f"({res.timing['wall_s']:.0f} s); sweep folder {out}", markup=False, soft_wrap=True)
    for _, r in runs[runs.state == "failed"].iterrows():
        err_console.print(f"failed: {r['run_id']}: {r['error']}", markup=False, highlight=False, soft_wrap=True)
    for line in res.eval_errors:
        err_console.print(f"evaluation failed: {line}", markup=False, highlight=False, soft_wrap=True)
    if res.interrupted:
        console.print(f"interrupted: rerun the same command to continue {out}", markup=False, soft_wrap=True)
        raise typer.Exit(130)
    if not res.summary.empty:
        rows = []
        table = res.summary
        pooled = set(table.group[table.repeat == "pooled"])  # single seeds: in the folder's summary.csv
        for _, r in table[(table.repeat == "pooled") | ~table.group.isin(pooled)].iterrows():
            rows.append([str(r["evaluation"]), str(r["controller"]), f"{r['mean_error']:.4f}\n"
                         f"{r['mean_error_ci_low']:.4f}-{r['mean_error_ci_high']:.4f}",
                         f"{r['e_ave']:.3f}\n{r['e_ave_ci_low']:.3f}-{r['e_ave_ci_high']:.3f}"])
        console.print(_metrics_table("sweep: mean (95 % Student t interval below; pooled rows: n = seeds) across "
                                     "seeds x repeats",
                                     [("evaluation", ""), ("group", ""), ("mean error", "[m]"), ("E_ave", "[√N]")],
                                     rows))
        diffs = res.differences
        if diffs is not None and not diffs.empty:  # each group minus the first, as the README says
            lines = ["differences (each group minus the first; 95 % interval, its method and n):"]
            for _, d in diffs[diffs.metric.isin(("mean_error", "mean_thrust"))].iterrows():
                unit = "m" if d["metric"] == "mean_error" else "N"
                basis = f"{d['ci_method']}, n = {int(d['ci_n'])}" if "ci_n" in d and d["ci_n"] == d["ci_n"] else ""
                lines.append(f"  {d['evaluation']}: {d['controller']} - {d['minus']}, {d['metric'].replace('_', ' ')}: "
                             f"{d['mean_difference']:+.4f} [{d['ci_low']:+.4f}, {d['ci_high']:+.4f}] {unit} "
                             f"({'excludes 0' if d['excludes_zero'] else 'includes 0'}; {basis})")
            console.print("\n".join(lines), markup=False, highlight=False)
    if res.failed or res.eval_errors:
        raise typer.Exit(1)


def _train_config_file(path: Path) -> dict:
    """TrainConfig fields from ``--config FILE`` (a ``[train]`` table, as a sweep file has, or the fields at the top)."""
    from dataclasses import fields

    from .fileio import read_table_file
    from .rl.train import TrainConfig

    data = read_table_file(path, "training config")
    data = data.get("train", data) if isinstance(data.get("train"), dict) else data
    names = [f.name for f in fields(TrainConfig)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise _input_error(f"--config {path}: unknown training setting '{unknown[0]}'; use any of {', '.join(names)}")
    if isinstance(data.get("randomize"), str):  # a spec file or identified:K, as --randomize takes it
        from .randomize import load_randomization

        data["randomize"] = load_randomization(data["randomize"], data.get("vessel")).to_dict()
    return dict(data)


def plugin_files(*specs, vessels=()) -> list[str]:
    """The files of plug-ins the command will import: ``.py`` files named by specs (controllers, estimators,
    trajectories), their settings files (``NAME:config=FILE``) and the ``effects`` of the vessel files given
    (inputs a command must not overwrite)."""
    from .errors import InputError
    from .model import read_vessel_file
    from .registry import spec_file, spec_settings_file

    out = [f for f in map(spec_file, specs) if f] + [f for f in map(spec_settings_file, specs) if f]
    for v in vessels:
        if v is None or not Path(str(v)).is_file():
            continue
        try:
            out += [f for f in map(spec_file, read_vessel_file(v)[0].effects) if f]
        except InputError:
            pass  # the vessel file's own check says what is wrong with it
    return out


def _json_option(flag: str, text: Optional[str]):
    """A JSON object given on the command line (None when not given)."""
    if text is None:
        return None
    from .fileio import loads_bounded

    try:
        value = loads_bounded(text)
    except ValueError as exc:
        why = f" ({exc})" if any(w in str(exc) for w in ("digits", "nested", "twice")) else ""
        shown = text if len(text) <= 40 else text[:37] + "..."
        raise _input_error(f"--{flag} {shown!r} is not JSON{why}; write e.g. '{{\"k4\": 0.33}}'") from None
    if not isinstance(value, dict):
        raise _input_error(f"--{flag} must be a JSON object, e.g. '{{\"k4\": 0.33}}'")
    return value


@app.command(cls=ListOptionsCommand)
@_one_line_errors
def tune(
    controller: str = typer.Argument(..., autocompletion=_complete_controllers,
                                     help=H("The controller to tune: nmpc, nmpc-offset-free, pid, or any with settings "
                                            "(fixed settings as NAME:key=value).")),
    space: Optional[list[str]] = typer.Option(None, help=H("Searched settings NAME=LOW:HIGH[:log] (kp[0]=0.1:5 for "
                                                           "an element); default: the controller's own space.")),
    trajectory: list[str] = typer.Option(["sinusoid"], "--trajectory", "-t", autocompletion=_complete_trajectories,
                                         help=H("Trajectories every trial runs.")),
    scenario: str = typer.Option("paper", "--scenario", "-s", autocompletion=_complete_scenarios,
                                 help=H("calm | paper | river | FILE.json")),
    repeats: int = typer.Option(3, help=H("Repeats per trajectory of every trial.")),
    seed: int = typer.Option(2_000_001, help=H("Base seed of the trials' repeats: a selection seed (from 1000000), "
                                               "never a report's.")),
    duration: Optional[float] = typer.Option(None, help=H("Seconds per run [s] (default: the trajectory's own).")),
    estimator: str = typer.Option("none", autocompletion=_complete_estimators, help=H(EST_HELP)),
    criterion: str = typer.Option("error", help=H("error | mean_thrust | e_ave | thrust_rate | power | "
                                                  "balanced:CONTROLLER (max of the error and thrust ratios to it).")),
    trials: int = typer.Option(20, help=H("Settings tried.")),
    plant: Optional[Path] = typer.Option(None, help=H("Vessel file of the simulated (true) vessel.")),
    vessel: Optional[Path] = typer.Option(None, help=H("Vessel file of the model the controller is given.")),
    policy: Optional[str] = typer.Option(None, help=H("Policy of a reference (balanced:drl) or of the tuned "
                                                      "controller.")),
    out: Path = typer.Option(..., "--out", "-o", help=H("Tune folder (rerun the same command to continue it).")),
    address: Optional[str] = typer.Option(None, help=H("Ray cluster address (default: a local Ray).")),
    cpus: Optional[int] = typer.Option(None, help=H("CPUs of the local Ray (default: all).")),
    force: bool = typer.Option(False, "--force", help=H("Start the tune folder over.")),
) -> None:
    """Search a controller's settings on selection seeds (Ray Tune, Optuna's sampler); the best as a settings file."""
    from .checks import outputs_apart
    from .tune import TuneSpec, default_space, parse_param, tune as run_tune

    outputs_apart({"out": out}, {"vessel": vessel, "plant": plant, "scenario": scenario, "policy": policy,
                                 "plug-in file": plugin_files(controller, *trajectory, estimator,
                                                              vessels=(vessel, plant))})
    params = tuple(parse_param(t) for t in space) if space else default_space(controller)
    spec = TuneSpec(controller, params, tuple(trajectory), scenario, repeats, seed, duration, estimator, criterion,
                    trials, None if plant is None else str(plant), None if vessel is None else str(vessel), policy)
    command = _command(f"tune {controller}", space=" ".join(space) if space else None,
                       trajectory=" ".join(trajectory), scenario=scenario, repeats=repeats, seed=seed,
                       duration=duration, estimator=None if estimator == "none" else estimator, criterion=criterion,
                       trials=trials, plant=plant, vessel=vessel, policy=policy, out=out, address=address, cpus=cpus)
    def started(row: dict) -> None:  # after every check: a bad input is one line, nothing before it
        if row.get("phase") == "start":
            err_console.print(f"tune {controller}: {trials} trials x {len(trajectory)} trajectories x {repeats} "
                              f"repeats on {'a local Ray' if address is None else address} ...", markup=False,
                              highlight=False)

    res = run_tune(spec, out, address=address, cpus=cpus, force=force, command=command, progress=started)
    if len(res.trials):
        top = res.trials.sort_values("score").head(5)
        settings = [c for c in top.columns if c.startswith("setting.")]
        rows = [[f"{r['score']:.4f}", f"{r['mean_error']:.4f}", f"{r['mean_thrust']:.3f}",
                 ", ".join(f"{c[8:]}={r[c]:.4g}" for c in settings)] for _, r in top.iterrows()]
        console.print(_metrics_table(f"best of {len(res.trials)} trials ({criterion}, selection seed {seed})",
                                     [("score", ""), ("mean error", "[m]"), ("mean thrust", "[N]"), ("settings", "")],
                                     rows))
        name = controller.split(":")[0]
        console.print(f"best settings in {out / 'best.json'}: use {name}:config={out / 'best.json'}",
                      markup=False, highlight=False, soft_wrap=True)
    for e in res.timing.get("errors", []):
        err_console.print(f"failed trial: {e}", markup=False, highlight=False, soft_wrap=True)
    if res.interrupted:
        console.print(f"interrupted: rerun the same command to continue {out}", markup=False)
        raise typer.Exit(130)
    if res.timing.get("errors"):
        raise typer.Exit(1)


@app.command()
@_one_line_errors
def export(
    policy: Path = typer.Argument(..., help=H("A TorchScript policy written by `asvctl train` (or a shipped name: "
                                              "default, paper, simple, robust, hybrid).")),
    onnx: bool = typer.Option(False, "--onnx", help=H("Write an ONNX model (needs the onnx extra).")),
    pt2: bool = typer.Option(False, "--pt2", help=H("Write a torch.export program (every asvctl command reads it "
                                                    "as a policy).")),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help=H("File to write (default: the policy's file "
                                                                   "name with .onnx or .pt2, in the current folder).")),
) -> None:
    """Export a policy to another format (ONNX, torch.export), with its metadata, checked against the original."""
    from .controllers.policy import SHIPPED, shipped_policy_path
    from .policyfile import export_onnx, export_pt2

    if onnx == pt2:
        raise _input_error("say which format to write: --onnx or --pt2 (one of them)")
    names = (*SHIPPED, "hybrid")  # the shipped policies (hybrid: the residual one)
    if not str(policy).strip() or str(policy) == ".":
        raise _input_error(f"name the policy to export: a .pt file or a shipped name ({', '.join(names)})")
    shipped = str(policy) in names and not policy.exists()
    src = shipped_policy_path(str(policy)) if shipped else policy
    if not src.exists():
        raise _input_error(f"policy file {policy} does not exist; pass a file written by `asvctl train` or a shipped "
                           f"name ({', '.join(names)})")
    from .errors import PolicyError

    dst = out or Path(src.name).with_suffix(".onnx" if onnx else ".pt2")
    from .checks import outputs_apart

    outputs_apart({"out": dst}, {"POLICY": src})
    try:
        (export_onnx if onnx else export_pt2)(src, dst)
    except PolicyError as exc:  # its message, not the --policy wording of track/compare
        raise PolicyError(str(exc)) from None
    what = "ONNX model" if onnx else "torch.export program"
    check = "with onnxruntime" if onnx else "on random observations"
    console.print(f"{what} written to {dst} (checked against {src} {check})", markup=False, highlight=False,
                  soft_wrap=True)


@app.command()
@_one_line_errors
def report(folder: Path = typer.Argument(..., help=H("A folder written by `asvctl compare`, a folder holding "
                                                     "such folders, a sweep folder or a training run folder.")),
           svg: bool = typer.Option(False, "--svg", help=H("Also write each figure as SVG beside its PNG (vector, "
                                                           "for a paper; a report takes about half again as long)."))
           ) -> None:
    """Figures (PNG), report.html (images embedded) and report.md from a compare folder (or each one under FOLDER)."""
    from .report import compare_folders, is_run_folder, report as run_report, report_run, report_sweep

    if is_run_folder(folder):
        files = report_run(folder, svg=svg)
        console.print(f"run report written to {files['html']}", markup=False)
        return
    from .folders import is_sweep_folder

    if is_sweep_folder(folder):
        files = report_sweep(folder, svg=svg)
        console.print(f"sweep report written to {files['html']} (and {files['md'].name}, {_figure_names(files, svg)})",
                      markup=False)
    from .folders import load_compare
    from .report import is_log_folder, report_logs

    if is_log_folder(folder):  # logs from `import`, `run` or `track`, no compare folder
        files = report_logs(folder, svg=svg)
        console.print(f"logs report written to {files['html']}", markup=False, highlight=False, soft_wrap=True)
        return
    subs = compare_folders(folder)
    for sub in subs:  # every folder checked before any report is written: a broken one leaves the others as they were
        load_compare(sub)
    for sub in subs:
        files = run_report(sub, svg=svg)
        console.print(f"report written to {files['html']} (and {files['md'].name}, {_figure_names(files, svg)})",
                      markup=False)
    incomplete = folder / "incomplete.json"
    if incomplete.is_file():  # a compare of several trajectories that stopped early: say what is missing
        from .fileio import read_json_file

        rec = read_json_file(incomplete, "incomplete record")
        if isinstance(rec, dict):
            missing = [t for t in rec.get("trajectories", []) if t not in rec.get("finished", [])]
            console.print(f"note: this compare stopped on trajectory {rec.get('stopped_on')} "
                          f"({rec.get('reason')}); not complete: {', '.join(map(str, missing)) or 'none'} "
                          f"({incomplete})", markup=False, highlight=False, soft_wrap=True)


def _figure_names(files: dict, svg: bool) -> str:
    """The figures a report wrote: each PNG, and its SVG with --svg."""
    figs = [p for k, p in files.items() if k not in ("html", "md")]
    return ", ".join(f"{p.name}{' + ' + p.with_suffix('.svg').name if svg else ''}" for p in figs)


def _short_names(names: list[str], width: int = 18) -> dict[str, str]:
    """Names as they fit a table column: themselves, or ``[1]``, ``[2]``... with a legend when any is long."""
    if all(len(n) <= width for n in names):
        return {n: n for n in names}
    return {n: (n if len(n) <= width else f"[{k + 1}]") for k, n in enumerate(names)}


def _ratio(value: float, base: float) -> str:
    """``value / base`` as ``1.23x``; two significant figures below 0.1 (never ``0.00x``), ``-`` without a base."""
    import math

    if not base or not math.isfinite(base) or not math.isfinite(value):
        return "-"
    r = value / base
    return f"{r:.2g}x" if abs(r) < 0.1 else f"{r:.2f}x"


def _interval_lines(res) -> str:
    """Mean error and mean thrust with their 95 % intervals (n and method named), and each group minus the first."""
    pooled = (res.summary["repeat"] == "pooled").any()
    first = res.summary.iloc[0]
    method = first.get("ci_method", "Student t")
    lines = [f"95 % {method} intervals, n = {res.repeats_done} repeats"
             + (" (pooled rows: n = training seeds, over the seeds' means)" if pooled else "") + " (asvctl.stats):"]
    for _, row in res.summary.iterrows():
        tag = f" (n = {int(row['members'])} seeds x {res.repeats_done} repeats)" if row.get("repeat") == "pooled" else ""
        text = (f"  {row['controller']}{tag}: mean error {row['mean_error']:.4f} [{row['mean_error_ci_low']:.4f}, "
                f"{row['mean_error_ci_high']:.4f}] m")
        if "mean_thrust_ci_low" in row:
            text += (f", mean thrust {row['mean_thrust']:.3f} [{row['mean_thrust_ci_low']:.3f}, "
                     f"{row['mean_thrust_ci_high']:.3f}] N")
        lines.append(text)
    names = {"mean_error": ("mean error", "m"), "mean_thrust": ("mean thrust", "N")}
    for _, d in res.differences.iterrows():
        if d["metric"] not in names:
            continue
        name, unit = names[d["metric"]]
        verdict = "excludes 0" if d["excludes_zero"] else "includes 0"
        basis = f"; {d['ci_method']}, n = {int(d['ci_n'])}" if "ci_n" in d and d["ci_n"] == d["ci_n"] else ""
        lines.append(f"  {d['controller']} - {d['minus']}, {name}: {d['mean_difference']:+.4f} "
                     f"[{d['ci_low']:+.4f}, {d['ci_high']:+.4f}] {unit} ({verdict}{basis})")
    return "\n".join(lines)


def _command(name: str, **options) -> str:
    """The resolved command line (every option that is set), recorded in run folders and logs."""
    parts = ["asvctl", name]
    for key, value in options.items():
        if value is True:  # a flag
            parts.append(f"--{key.replace('_', '-')}")
        elif value is not None and value is not False:
            parts += [f"--{key.replace('_', '-')}", str(value)]
    return " ".join(parts)


def _nmpc_options(controller: str, config: Optional[Path], horizon: Optional[int], solver: Optional[str]) -> dict:
    """NMPC settings from --nmpc-config and the --horizon/--solver overrides, for a controller whose settings are
    NMPC settings (the built-in NMPCs, or a plug-in that takes them); empty otherwise."""
    from .controllers import CONTROLLERS
    from .controllers.nmpc import NMPCSettings
    from .registry import parse_spec

    overrides = {k: v for k, v in (("horizon", horizon), ("solver", solver)) if v is not None}
    settings_cls = CONTROLLERS.entry(parse_spec(controller)[0]).settings
    if not (isinstance(settings_cls, type) and issubclass(settings_cls, NMPCSettings)):
        if overrides or config is not None:
            raise _input_error(f"--nmpc-config, --horizon and --solver apply to nmpc controllers, not '{controller}'")
        return {}
    if config is None:
        return {"settings": NMPCSettings(**overrides)}
    from dataclasses import fields

    # the spec's own settings (nmpc:solver=sqp-rti) take part in the file's check too; they still apply over it
    names = {f.name for f in fields(NMPCSettings)}
    spec_options = {k: v for k, v in parse_spec(controller)[1].items() if k in names}
    return {"settings": NMPCSettings.from_file(config, **{**spec_options, **overrides})}


def _input_error(msg: str):
    from .errors import InputError

    return InputError(msg)


def _empty_value(argv: list[str]) -> str | None:
    """An empty word on the command line (``--vessel ''``, ``--out=``, ``identify ''``) is a mistake, never a path:
    pathlib would read it as the current folder."""
    for k, word in enumerate(argv):
        if word == "--":
            return None
        if word.startswith("--") and word.endswith("=") and len(word) > 3:
            return f"{word[:-1]} got an empty value; give a value or leave the option out"
        if word == "":
            before = argv[k - 1] if k else ""
            if before.startswith("-") and "=" not in before:
                return f"{before} got an empty value; give a value or leave the option out"
            return "an empty argument ('') on the command line; give a file name or leave it out"
    return None


def run(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv`` and return the exit code; usage errors, too, are one line on stderr."""
    try:  # typer >= 0.20 carries its own click; older ones use click's classes
        from typer.exceptions import TyperException as UsageProblem
    except ImportError:  # pragma: no cover
        from click import ClickException as UsageProblem

    from .interrupts import install

    install()  # Ctrl-C reaches the command even while CasADi runs (asvctl.interrupts)
    import warnings

    from .errors import AsvctlWarning

    shown, seen = warnings.showwarning, set()

    def one_line(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, AsvctlWarning):
            if str(message) in seen:  # once per command, however many runs raise it
                return
            seen.add(str(message))
            err_console.print(f"warning: {message}", style="yellow", markup=False, highlight=False, soft_wrap=True)
        else:
            shown(message, category, filename, lineno, file, line)

    empty = _empty_value(sys.argv[1:] if argv is None else argv)
    if empty:
        _error(empty)
        return 2
    warnings.showwarning = one_line
    try:
        rv = app(args=argv, prog_name="asvctl", standalone_mode=False)
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        return 130
    except UsageProblem as exc:  # a bad option value, a missing argument, an unknown option
        ctx = getattr(exc, "ctx", None)
        hint = f" (see {ctx.command_path} --help)" if ctx is not None else " (see asvctl --help)"
        _error(exc.format_message() + hint)
        return exc.exit_code
    finally:
        warnings.showwarning = shown
    return rv if isinstance(rv, int) else 0


def main() -> None:  # console-script entry point
    sys.exit(run())


if __name__ == "__main__":
    main()
