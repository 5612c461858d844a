"""The ``asvctl`` command line: parse options, call the library, print with rich.

Every library error (:class:`asvctl.errors.AsvctlError`) becomes one line on
stderr and exit code 2; nothing else in the package imports typer or rich.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Callable, Optional

import typer
from rich.console import Console
from rich.table import Table

from .errors import AsvctlError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Trajectory-tracking control of small autonomous surface vessels.")
console = Console()
err_console = Console(stderr=True)


@app.callback()
def _root(version: bool = typer.Option(False, "--version", help="Print the version and exit.")) -> None:
    """asvctl: logs -> identify -> vessel file -> train -> policy -> track / compare -> report."""
    if version:
        from . import __version__

        console.print(f"asvctl {__version__}")
        raise typer.Exit(0)


def _one_line_errors(fn: Callable) -> Callable:
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except AsvctlError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
    return wrapper


@app.command()
@_one_line_errors
def track(
    controller: str = typer.Option("pid", "--controller", "-c", help="pid | excitation | nmpc | nmpc-offset-free"),
    trajectory: str = typer.Option("sinusoid", "--trajectory", "-t", help="sinusoid | c-curve | line | random-sinusoid"),
    scenario: str = typer.Option("calm", "--scenario", "-s", help="calm | paper | FILE.json"),
    seed: int = typer.Option(0, help="Seeds disturbances, noise and the controller's randomness."),
    duration: Optional[float] = typer.Option(None, help="Seconds to simulate [default: the trajectory's own]."),
    vessel: Optional[Path] = typer.Option(None, help="Vessel file (asvctl.vessel/1) for the simulated vessel and the controller's model."),
    out: Path = typer.Option(Path("out/track.parquet"), "--out", "-o", help="Parquet log to write."),
    nmpc_config: Optional[Path] = typer.Option(None, help="JSON file of NMPC settings (horizon, weights, solver, ...)."),
    horizon: Optional[int] = typer.Option(None, help="NMPC horizon in steps of 0.1 s [default: 40]."),
    solver: Optional[str] = typer.Option(None, help="NMPC solver: sqp-rti | fatrop | ipopt [default: sqp-rti]."),
) -> None:
    """Run one controller on one reference trajectory in the simulator and log it to Parquet."""
    from .controllers import make_controller
    from .disturbances import load_scenario
    from .evaluate import metrics, run_tracking
    from .logs import write_log
    from .model import load_vessel
    from .trajectories import make_trajectory

    if duration is not None and duration <= 0:
        raise _input_error(f"--duration must be > 0 s, got {duration:g}")
    ctrl = make_controller(controller, **_nmpc_options(controller, nmpc_config, horizon, solver))
    traj = make_trajectory(trajectory, seed=seed)
    sc = load_scenario(scenario)
    params = load_vessel(vessel)
    log = run_tracking(ctrl, traj, params=params, scenario=sc, seed=seed, duration=duration)
    log.meta["command"] = " ".join(["asvctl", *sys.argv[1:]]) if sys.argv and "asvctl" in sys.argv[0] else None
    write_log(out, log.data, log.meta)
    m = metrics(log.data)
    table = Table(title=f"asvctl track: {controller} on {trajectory} ({sc.name}, seed {seed})", show_header=True)
    for col in ("duration [s]", "mean error [m]", "RMSE [m]", "E_ave [N]", "log"):
        table.add_column(col)
    table.add_row(f"{log.meta['duration']:g}", f"{m.mean_error:.4f}", f"{m.rmse:.4f}", f"{m.e_ave:.3f}", str(out))
    console.print(table)


@app.command()
@_one_line_errors
def identify(
    logs: list[Path] = typer.Argument(..., help="Parquet logs with t, u, v, r, f1..f4 (current_u/current_v used if present)."),
    out: Path = typer.Option(Path("vessel.json"), "--out", "-o", help="Vessel file to write."),
    a: float = typer.Option(0.45, help="Lever arm of the left/right thrusters [m]."),
    b: float = typer.Option(0.90, help="Lever arm of the bow/stern thrusters [m]."),
    f_max: float = typer.Option(6.0, "--f-max", help="Thrust limit written into the vessel file [N]."),
    method: str = typer.Option("simulation", help="equation | simulation (equation error, then simulation error)."),
    validation_fraction: float = typer.Option(0.2, help="Share of each file (its end) held out for validation."),
) -> None:
    """Least-squares fit of M and D from logs, written to a vessel file."""
    from .identify import THETA_NAMES, identify as run_identify
    from .model import save_vessel

    res = run_identify(logs, a=a, b=b, f_max=f_max, method=method, validation_fraction=validation_fraction)
    save_vessel(out, res.params, res.to_dict())
    table = Table(title=f"asvctl identify ({method}): {sum(f['rows'] for f in res.files)} rows from {len(res.files)} file(s)")
    for col in ("parameter", "estimate", "std. error", "equation error"):
        table.add_column(col, justify="right")
    for name, est, se, eq in zip(THETA_NAMES, res.theta, res.stderr, res.theta_equation):
        table.add_row(name, f"{est:.4g}", f"{se:.2g}", f"{eq:.4g}")
    console.print(table)
    console.print("held-out NRMSE  " + "  ".join(f"{k} {v:.3f}" for k, v in res.nrmse.items())
                  + f"   condition number {res.condition_number:.3g}")
    for note in res.notes:
        console.print(f"note: {note}")
    console.print(f"vessel file written to {out}")


def _nmpc_options(controller: str, config: Optional[Path], horizon: Optional[int], solver: Optional[str]) -> dict:
    """NMPC settings from --nmpc-config and the --horizon/--solver overrides (empty for other controllers)."""
    overrides = {k: v for k, v in (("horizon", horizon), ("solver", solver)) if v is not None}
    if not controller.startswith("nmpc"):
        if overrides or config is not None:
            raise _input_error(f"--nmpc-config, --horizon and --solver apply to nmpc controllers, not '{controller}'")
        return {}
    from .controllers.nmpc import NMPCSettings

    settings = NMPCSettings.from_file(config, **overrides) if config is not None else NMPCSettings(**overrides)
    return {"settings": settings}


def _input_error(msg: str):
    from .errors import InputError

    return InputError(msg)


def main() -> None:  # console-script entry point
    app()


if __name__ == "__main__":
    main()
