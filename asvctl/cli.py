"""The ``asvctl`` command line: parse options, call the library, print with rich.

Every library error (:class:`asvctl.errors.AsvctlError`) becomes one line on
stderr and exit code 2; nothing else in the package imports typer or rich.
"""

from __future__ import annotations

import functools
import os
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


def _error(message: str) -> None:
    """One line on stderr (never wrapped, never parsed as rich markup)."""
    err_console.print("error: " + " ".join(str(message).split()), style="bold red", markup=False, highlight=False,
                      soft_wrap=True)


def _one_line_errors(fn: Callable) -> Callable:
    """Library errors and file-system errors become one line and exit 2; anything else one line and exit 1."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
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


@app.command()
@_one_line_errors
def track(
    controller: str = typer.Option("pid", "--controller", "-c", help="pid | excitation | nmpc | nmpc-offset-free | drl"),
    trajectory: str = typer.Option("sinusoid", "--trajectory", "-t", help="sinusoid | c-curve | line | random-sinusoid"),
    scenario: str = typer.Option("calm", "--scenario", "-s", help="calm | paper | FILE.json"),
    seed: int = typer.Option(0, help="Seeds disturbances, noise and the controller's randomness."),
    duration: Optional[float] = typer.Option(None, help="Seconds to simulate [default: the trajectory's own]."),
    vessel: Optional[Path] = typer.Option(None, help="Vessel file (asvctl.vessel/1) for the simulated vessel and the controller's model."),
    out: Path = typer.Option(Path("out/track.parquet"), "--out", "-o", help="Parquet log to write."),
    nmpc_config: Optional[Path] = typer.Option(None, help="JSON file of NMPC settings (horizon, weights, solver, ...)."),
    horizon: Optional[int] = typer.Option(None, help="NMPC horizon in steps of 0.1 s [default: 40]."),
    solver: Optional[str] = typer.Option(None, help="NMPC solver: sqp-rti | fatrop | ipopt [default: sqp-rti]."),
    policy: Optional[Path] = typer.Option(None, help="TorchScript policy for --controller drl [default: the shipped one]."),
) -> None:
    """Run one controller on one reference trajectory in the simulator and log it to Parquet."""
    from . import checks
    from .controllers import make_controller
    from .disturbances import load_scenario
    from .evaluate import metrics, run_tracking
    from .logs import write_log
    from .model import load_vessel
    from .sim import DT
    from .trajectories import make_trajectory

    checks.seed(seed)
    checks.duration(duration, DT)
    checks.output_file(out)
    options = _nmpc_options(controller, nmpc_config, horizon, solver)
    if policy is not None:
        if controller != "drl":
            raise _input_error(f"--policy applies to --controller drl, not '{controller}'")
        options["policy"] = policy
    ctrl = make_controller(controller, **options)
    traj = make_trajectory(trajectory, seed=seed)
    sc = load_scenario(scenario)
    params = load_vessel(vessel)
    log = run_tracking(ctrl, traj, params=params, scenario=sc, seed=seed, duration=duration)
    log.meta["command"] = _command("track", controller=controller, trajectory=trajectory, scenario=scenario, seed=seed,
                                   duration=duration, vessel=vessel, out=out, nmpc_config=nmpc_config,
                                   horizon=horizon, solver=solver, policy=policy)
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
    from . import checks
    from .identify import THETA_NAMES, identify as run_identify
    from .model import save_vessel

    checks.output_file(out)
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
        if note.startswith("warning:"):
            err_console.print(note, style="yellow", markup=False, highlight=False, soft_wrap=True)
        else:
            console.print(f"note: {note}", markup=False, highlight=False)
    console.print(f"vessel file written to {out}")


#: train options that define a run; on --resume each must be left out or agree with the run's config
RESUME_FIXED = ("reward", "scenario", "vessel", "seed", "obs_noise", "batch_size", "eval_every")


@app.command()
@_one_line_errors
def train(
    ctx: typer.Context,
    episodes: int = typer.Option(3000, help="Training episodes (the paper: about 3000); with --resume, further episodes."),
    reward: str = typer.Option("paper", help="paper (five terms) | simple (position + heading, the ablation)."),
    scenario: str = typer.Option("paper", help="Training disturbances: calm | paper | FILE.json."),
    vessel: Optional[Path] = typer.Option(None, help="Vessel file; Roboat defaults without it."),
    seed: int = typer.Option(0, help="Seeds the environment, exploration noise and networks."),
    obs_noise: Optional[float] = typer.Option(None, help="Training measurement-noise std on all six state components [default: the scenario's]."),
    batch_size: int = typer.Option(64, help="DDPG minibatch size."),
    eval_every: int = typer.Option(100, help="Evaluate (and checkpoint) every this many episodes."),
    threads: int = typer.Option(1, help="torch threads."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Run folder [default: runs/<reward>-seed<seed>]."),
    resume: Optional[Path] = typer.Option(None, help="Continue the run in this folder for --episodes more episodes."),
    force: bool = typer.Option(False, "--force", help="Replace an existing run folder (its files are deleted)."),
) -> None:
    """Train a DDPG tracking policy and export it as TorchScript (run folder: config, curve, policies)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .rl.train import TrainConfig, check_run_folder, train as run_train

    given = {name for name in RESUME_FIXED if ctx.get_parameter_source(name).name == "COMMANDLINE"}
    if resume is not None:
        import json as _json
        from dataclasses import replace

        if out is not None or force:
            raise _input_error("--resume continues the run in its own folder; drop --out and --force")
        check_run_folder(resume, resume=True, force=False)
        try:
            cfg = TrainConfig.from_dict(_json.loads((resume / "config.json").read_text()))
        except (ValueError, TypeError) as exc:
            raise _input_error(f"--resume {resume}: config.json is not a valid run config ({exc})") from None
        asked = {"reward": reward, "scenario": scenario, "vessel": str(vessel) if vessel else None, "seed": seed,
                 "obs_noise": obs_noise, "batch_size": batch_size, "eval_every": eval_every}
        clash = [n for n in sorted(given) if asked[n] != getattr(cfg, n)]
        if clash:
            n = clash[0]
            raise _input_error(f"--{n.replace('_', '-')} {asked[n]} contradicts the run being resumed "
                               f"({n} = {getattr(cfg, n)}); drop it, or start a new run with --out")
        cfg = replace(cfg, episodes=episodes, threads=threads)
        run_dir = resume
    else:
        cfg = TrainConfig(episodes=episodes, reward=reward, scenario=scenario,
                          vessel=str(vessel) if vessel else None, seed=seed, obs_noise=obs_noise,
                          batch_size=batch_size, eval_every=eval_every, threads=threads)
        run_dir = out or Path("runs") / f"{reward}-seed{seed}"
        check_run_folder(run_dir, resume=False, force=force)
    from .disturbances import load_scenario
    from .model import load_vessel

    load_scenario(cfg.scenario), load_vessel(cfg.vessel)  # fail fast on bad names/files
    command = _command("train", episodes=episodes, reward=cfg.reward, scenario=cfg.scenario, vessel=cfg.vessel,
                       seed=cfg.seed, obs_noise=cfg.obs_noise, batch_size=cfg.batch_size, eval_every=cfg.eval_every,
                       threads=cfg.threads, out=None if resume else run_dir, resume=resume)
    with Progress(TextColumn("[bold]train[/]"), BarColumn(), TextColumn("{task.completed}/{task.total} episodes"),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console) as bar:
        task = bar.add_task("train", total=cfg.episodes, info="")
        window: list[float] = []
        last_eval = [float("nan")]

        def progress(row: dict) -> None:
            window.append(row["return"])
            del window[:-20]
            if row["eval_mean_error"] == row["eval_mean_error"]:
                last_eval[0] = row["eval_mean_error"]
            bar.update(task, advance=1, info=f"steps {row['steps']}  mean return {sum(window) / len(window):.1f}  "
                                              f"eval error {last_eval[0]:.3f} m")

        res = run_train(cfg, run_dir, resume=resume is not None, force=force, command=command, progress=progress)
    state = "interrupted, checkpoint saved" if res.interrupted else "done"
    console.print(f"{state}: {res.episodes} episodes, {res.steps} steps, {res.wall_s:.0f} s; "
                  f"best eval error {res.best_eval_error:.4f} m; policy {res.run_dir / 'policy.pt'}", markup=False)
    if res.interrupted:
        console.print(f"continue with: asvctl train --resume {res.run_dir} --episodes N", markup=False)


@app.command()
@_one_line_errors
def compare(
    controllers: list[str] = typer.Argument(..., help="Controllers to compare: drl, nmpc, nmpc-offset-free, pid."),
    trajectory: str = typer.Option("sinusoid", "--trajectory", "-t", help="sinusoid | c-curve | line"),
    scenario: str = typer.Option("paper", "--scenario", "-s", help="calm | paper | FILE.json"),
    repeats: int = typer.Option(3, help="Repeats; each repeat draws one disturbance/noise realisation for all controllers."),
    seed: int = typer.Option(0, help="Base seed of the repeats."),
    policy: Optional[Path] = typer.Option(None, help="TorchScript policy for drl [default: the shipped one]."),
    vessel: Optional[Path] = typer.Option(None, help="Vessel file (simulated vessel and controllers' model)."),
    duration: Optional[float] = typer.Option(None, help="Seconds per run [default: the trajectory's own]."),
    out: Path = typer.Option(Path("out/compare"), "--out", "-o", help="Folder for logs, summary and settings."),
    force: bool = typer.Option(False, "--force", help="Replace an existing compare folder once the new one is complete."),
) -> None:
    """Run controllers side by side on one trajectory with the same disturbances; tabulate the metrics."""
    from .evaluate import CompareInterrupted, compare as run_compare

    try:
        with console.status("running") as status:
            res = run_compare(controllers, trajectory, scenario=scenario, repeats=repeats, seed=seed, policy=policy,
                              vessel=vessel, out_dir=out, duration=duration, force=force,
                              progress=lambda row: status.update(f"{row['controller']} repeat {row['repeat']} done"))
    except CompareInterrupted:
        err_console.print(f"interrupted before the first repeat finished: nothing kept, {out} left as it was",
                          markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(130) from None
    first = res.summary.iloc[0]
    table = Table(title=f"asvctl compare on {trajectory} ({scenario}, {res.repeats_done} repeats; "
                        f"ratio to {first['controller']})")
    cols = [("mean error [m]", "mean_error", "{:.4f}"), ("RMSE [m]", "rmse", "{:.4f}"),
            ("heading RMSE [rad]", "heading_rmse", "{:.4f}"), ("E_ave [N]", "e_ave", "{:.3f}"),
            ("compute median [ms]", "compute_median_s", "{:.3f}"), ("compute p99 [ms]", "compute_p99_s", "{:.3f}")]
    table.add_column("controller")
    for title, _, _ in cols:
        table.add_column(title.replace("[", "\\["), justify="right")
    for _, row in res.summary.iterrows():
        cells = []
        for _, key, fmt in cols:
            scale = 1e3 if key.startswith("compute") else 1.0
            ratio = row[key] / first[key] if first[key] else float("nan")
            cells.append(f"{fmt.format(row[key] * scale)} ({ratio:.2f}x)")
        table.add_row(row["controller"], *cells)
    console.print(table)
    if res.interrupted:
        console.print(f"interrupted: kept the {res.repeats_done} of {repeats} repeats that finished for every "
                      f"controller in {out} (summary over those)", markup=False)
    else:
        console.print(f"logs, summary.parquet/csv and settings.json in {out}", markup=False)


@app.command()
@_one_line_errors
def report(folder: Path = typer.Argument(..., help="A folder written by `asvctl compare`, or a folder holding such folders.")) -> None:
    """Figures (PNG), report.html (images embedded) and report.md from a compare folder (or each one under FOLDER)."""
    from .report import compare_folders, report as run_report

    for sub in compare_folders(folder):
        files = run_report(sub)
        console.print(f"report written to {files['html']} (and {files['md'].name}, "
                      f"{', '.join(p.name for k, p in files.items() if k not in ('html', 'md'))})", markup=False)


def _command(name: str, **options) -> str:
    """The resolved command line (every option that is set), recorded in run folders and logs."""
    parts = ["asvctl", name]
    for key, value in options.items():
        if value is not None:
            parts += [f"--{key.replace('_', '-')}", str(value)]
    return " ".join(parts)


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


def run(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv`` and return the exit code; usage errors, too, are one line on stderr."""
    try:  # typer >= 0.20 carries its own click; older ones use click's classes
        from typer.exceptions import TyperException as UsageProblem
    except ImportError:  # pragma: no cover
        from click import ClickException as UsageProblem

    from .interrupts import install

    install()  # Ctrl-C reaches the command even while CasADi runs (asvctl.interrupts)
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
    return rv if isinstance(rv, int) else 0


def main() -> None:  # console-script entry point
    sys.exit(run())


if __name__ == "__main__":
    main()
