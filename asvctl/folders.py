"""Every folder asvctl writes — run, compare and sweep folders — its layout, readers and writers.

The file names of each layout are the constants below; no other module spells them. A *run
folder* is one ``asvctl train`` run; a *compare folder* one ``asvctl compare`` (a trajectory);
a *sweep folder* indexes run folders and compare folders. Reports read these folders through the
readers here; nothing reads another module's private helper for a layout.

Run folder (``asvctl train``)::

    config.json            the resolved TrainConfig
    command.txt            the command line (one line per start or resume)
    versions.json          every package that shapes the result, and the git commit of a checkout
    learning_curve.parquet one row per episode (steps, return, length, eval error where evaluated)
    learning_curve.png     return and evaluation error over the episodes
    monitor.csv            SB3's Monitor: reward, length and time of every episode
    logs/part<K>/          SB3's logger for the K-th start
    policy.pt              best policy by the held-out evaluation (TorchScript, thrust in N)
    policy_last.pt         the last policy
    model_last.zip, replay.npz, rng_state.pkl, checkpoint.json   the checkpoint for --resume

Compare folder (``asvctl compare``)::

    <controller>-<trajectory>-<repeat>.parquet   every run's log
    summary.parquet, summary.csv                 one row per run, then the aggregate / pooled rows
    differences.csv                              each group minus the first, paired by repeat
    settings.json                                schema asvctl.compare/1: what ran
    report.html, report.md, *.png, (*.svg)       written by ``asvctl report`` (the SVGs with ``--svg``)

Sweep folder (``asvctl sweep``)::

    sweep.json, command.txt, versions.json, runs/<run-id>/ (a run folder) with sweep-run.json,
    eval/<trajectory>[@<plant>]/ (a compare folder), runs.csv, summary.csv, differences.csv, timing.json
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from .errors import InputError

# ---------------------------------------------------------------- run folders

CONFIG = "config.json"
COMMAND = "command.txt"
VERSIONS = "versions.json"
CURVE = "learning_curve.parquet"
CURVE_PNG = "learning_curve.png"
MONITOR = "monitor.csv"
SB3_LOGS = "logs"
POLICY = "policy.pt"
POLICY_LAST = "policy_last.pt"
MODEL_LAST = "model_last.zip"
REPLAY = "replay.npz"
RNG_STATE = "rng_state.pkl"
CHECKPOINT = "checkpoint.json"
#: what a run folder must hold to be resumed
CHECKPOINT_FILES = (CONFIG, MODEL_LAST, CHECKPOINT, RNG_STATE, REPLAY)


def is_run_folder(folder: Path) -> bool:
    """A training run folder (``asvctl train``): config.json and learning_curve.parquet."""
    folder = Path(folder)
    return (folder / CONFIG).is_file() and (folder / CURVE).is_file()


def read_counters(run_dir: Path) -> dict[str, Any] | None:
    """The checkpoint's counters (episodes, steps, wall_s), None when there is no readable one."""
    try:
        counters = json.loads((Path(run_dir) / CHECKPOINT).read_text())
        int(counters["episodes"])
    except (ValueError, KeyError, TypeError, OSError):
        return None
    return counters if isinstance(counters, dict) else None


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """The run's ``config.json`` as a dict (raises OSError / ValueError as the file is missing or damaged)."""
    d = json.loads((Path(run_dir) / CONFIG).read_text())
    if not isinstance(d, dict):
        raise ValueError(f"{run_dir}/{CONFIG} is not a table of settings")
    return d


def append_command(folder: Path, command: str) -> None:
    """Add one line to the folder's ``command.txt`` (every start and resume)."""
    with open(Path(folder) / COMMAND, "a") as fh:
        fh.write(command + "\n")


def write_versions(folder: Path, versions: dict[str, Any]) -> None:
    from .fileio import atomic_write_text

    atomic_write_text(Path(folder) / VERSIONS, json.dumps(versions, indent=2) + "\n")


# ---------------------------------------------------------------- compare folders

COMPARE_SCHEMA = "asvctl.compare/1"
SETTINGS = "settings.json"
SUMMARY = "summary.parquet"
SUMMARY_CSV = "summary.csv"
DIFFERENCES = "differences.csv"
MANIFEST = "sha256.json"  # SHA-256 of the files below, written last by a compare
MANIFEST_FILES = (SETTINGS, SUMMARY, SUMMARY_CSV, DIFFERENCES)
REPORT_HTML = "report.html"
REPORT_MD = "report.md"


def file_part(text: str) -> str:
    """``text`` made safe as part of a file name (runs of other characters become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", text).strip("_") or "x"


def log_name(controller: str, trajectory: str, repeat: int) -> str:
    """File name of one run's log in a compare folder (labels and specs made file-name safe)."""
    return f"{file_part(controller)}-{file_part(trajectory)}-{repeat}.parquet"


def run_rows(summary):
    """The per-run rows of a compare summary (not its ``aggregate`` and ``pooled`` rows)."""
    return summary[~summary["repeat"].astype(str).isin(("aggregate", "pooled"))]


def summary_rows(summary):
    """The ``aggregate`` and ``pooled`` rows of a compare summary."""
    return summary[summary["repeat"].astype(str).isin(("aggregate", "pooled"))]


def is_compare_folder(folder: Path) -> bool:
    try:
        return json.loads((Path(folder) / SETTINGS).read_text()).get("schema") == COMPARE_SCHEMA
    except (OSError, ValueError, AttributeError):
        return False


def compare_folders(folder: str | Path) -> list[Path]:
    """``folder`` itself when it is a compare folder, else every compare folder below it (sorted)."""
    folder = Path(folder)
    if not folder.exists():
        raise InputError(f"{folder} does not exist; pass the --out folder of `asvctl compare`")
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; pass the --out folder of `asvctl compare`")
    if (folder / SETTINGS).is_file() or (folder / SUMMARY).is_file():
        return [folder]  # a compare folder, perhaps a broken one: load_compare says what is wrong
    found = sorted(p.parent for p in folder.rglob(SETTINGS)
                   if not any(part.startswith(".") for part in p.relative_to(folder).parts)
                   and is_compare_folder(p.parent))
    if not found:
        raise InputError(f"{folder} holds no compare folder ({SETTINGS} of schema {COMPARE_SCHEMA}); "
                         "run `asvctl compare ... --out FOLDER` first")
    return found


_HINT = "; rerun `asvctl compare ... --out FOLDER --force`"


def read_compare_settings(folder: Path) -> dict:
    """settings.json of a compare folder, checked for the keys the report reads."""
    folder = Path(folder)
    sfile = folder / SETTINGS
    broken = f"{folder}: {SETTINGS} is damaged"
    if not sfile.is_file():
        raise InputError(f"{folder} is not a compare folder (no {SETTINGS}); run `asvctl compare ... --out FOLDER` "
                         "first")
    try:
        settings = json.loads(sfile.read_text())
    except (ValueError, UnicodeDecodeError):
        raise InputError(f"{broken} (not valid JSON){_HINT}") from None
    if not isinstance(settings, dict) or settings.get("schema") != COMPARE_SCHEMA:
        raise InputError(f"{folder} is not a compare folder ({SETTINGS} is not of schema {COMPARE_SCHEMA}); "
                         "run `asvctl compare ... --out FOLDER` first")
    ok = (isinstance(settings.get("controllers"), list) and settings["controllers"]
          and all(isinstance(c, str) for c in settings["controllers"])
          and isinstance(settings.get("repeats"), int) and not isinstance(settings["repeats"], bool)
          and 1 <= settings["repeats"] <= 1000 and isinstance(settings.get("trajectory_name"), str)
          and isinstance(settings.get("scenario"), dict) and isinstance(settings.get("seed"), int))
    if not ok:
        raise InputError(f"{broken} (controllers, repeats, trajectory_name, scenario or seed missing or of the "
                         f"wrong type){_HINT}")
    return settings


def load_compare(folder: str | Path):
    """Settings, summary table and logs (``{(controller, repeat): Log}``) of a compare folder.

    The folder must be consistent: every log the settings name is present, there is no other
    log, and each log's metrics equal its row of the summary. Anything else is refused.
    """
    import numpy as np
    import pandas as pd

    from .logs import read_log
    from .metrics import SUMMARY_METRICS, log_metrics

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; pass the --out folder of `asvctl compare`")
    settings = read_compare_settings(folder)
    _check_manifest(folder, settings)
    spath = folder / SUMMARY
    if not spath.is_file():
        raise InputError(f"{folder}: {SUMMARY} is missing (the compare did not finish){_HINT}")
    try:
        summary = pd.read_parquet(spath)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise InputError(f"{folder}: {SUMMARY} is damaged ({type(exc).__name__}){_HINT}") from None
    need = {"controller", "repeat", *SUMMARY_METRICS[:6]}  # the failure columns are newer: shown when present
    if not need <= set(summary.columns):
        raise InputError(f"{folder}: {SUMMARY} lacks columns {', '.join(sorted(need - set(summary.columns)))}{_HINT}")
    name, ctrls, repeats = settings["trajectory_name"], settings["controllers"], settings["repeats"]
    expected = {log_name(c, name, r): (c, r) for c in ctrls for r in range(repeats)}
    extra = sorted(p.name for p in folder.glob("*.parquet") if p.name != SUMMARY and p.name not in expected)
    if extra:
        raise InputError(f"{folder}: log {extra[0]} is not part of this compare (settings name "
                         f"{len(expected)} logs); the folder is mixed{_HINT}")
    runs = run_rows(summary)
    logs = {}
    for fname, (c, r) in expected.items():
        path = folder / fname
        if not path.is_file():
            raise InputError(f"{folder}: log {fname} is missing{_HINT}")
        sums = settings.get("log_sha256") or {}
        if fname in sums and file_sha256(path) != sums[fname]:
            raise InputError(f"{folder}: log {fname} was changed after the compare wrote it (its SHA-256 differs "
                             f"from {SETTINGS}'s){_HINT}")
        log = read_log(path, required=["t", "x", "y", "psi", "f1", "f2", "f3", "f4", "x_ref", "y_ref", "psi_ref"])
        row = runs[(runs["controller"] == c) & (runs["repeat"].astype(str) == str(r))]
        if len(row) != 1:
            raise InputError(f"{folder}: {SUMMARY} has {len(row)} rows for {c} repeat {r}, expected 1{_HINT}")
        meta = log.meta
        seeds = settings.get("repeat_seeds") or []
        for key, want in (("controller_label", c), ("repeat", r), ("seed", seeds[r] if r < len(seeds) else None)):
            if key in meta and want is not None and meta[key] != want:
                raise InputError(f"{folder}: log {fname} says {key} = {meta[key]!r}, the compare ran {want!r}; the "
                                 f"folder is mixed{_HINT}")
        got = log_metrics(log).as_dict()
        for key in SUMMARY_METRICS:  # every figure, recomputed from the log (thrusts, states, compute times)
            if key in row and not np.isclose(got[key], float(row[key].iloc[0]), rtol=1e-9, atol=1e-12):
                raise InputError(f"{folder}: log {fname} does not match {SUMMARY} ({key} {got[key]:.6g} vs "
                                 f"{float(row[key].iloc[0]):.6g}); the folder is mixed{_HINT}")
        logs[(c, r)] = log
    if len(runs) != len(expected):
        raise InputError(f"{folder}: {SUMMARY} has {len(runs)} runs but settings name {len(expected)}{_HINT}")
    _check_derived(folder, summary, runs)
    return settings, summary, logs


def _check_derived(folder: Path, summary, runs) -> None:
    """summary.csv holds what summary.parquet holds, and differences.csv is what the runs give (recomputed): a
    file edited together with its checksum is still refused."""
    import numpy as np
    import pandas as pd

    from .metrics import SUMMARY_METRICS, summarize

    def disagree(name: str, why: str) -> InputError:
        return InputError(f"{folder}: {name} disagrees with the runs ({why}); the folder was edited{_HINT}")

    if (folder / SUMMARY_CSV).is_file():
        csv = pd.read_csv(folder / SUMMARY_CSV)
        if len(csv) != len(summary) or list(csv.columns) != list(summary.columns):
            raise disagree(SUMMARY_CSV, f"{len(csv)} rows and {len(csv.columns)} columns against {SUMMARY}'s "
                                        f"{len(summary)} and {len(summary.columns)}")
        for col in summary.columns:
            a, b = summary[col], csv[col]
            if pd.api.types.is_numeric_dtype(a) and pd.api.types.is_numeric_dtype(b):
                same = np.isclose(a.to_numpy(float), b.to_numpy(float), rtol=1e-9, atol=1e-12, equal_nan=True)
            else:
                same = (a.astype(str).to_numpy() == b.astype(str).to_numpy()) | (a.isna() & b.isna()).to_numpy()
            if not same.all():
                raise disagree(SUMMARY_CSV, f"column {col} differs from {SUMMARY}")
    complete = set(SUMMARY_METRICS) <= set(runs.columns)  # a folder from before a metric: not recomputable
    if complete and (folder / DIFFERENCES).is_file() and (folder / DIFFERENCES).stat().st_size > 1:
        try:
            have = pd.read_csv(folder / DIFFERENCES)
        except (ValueError, pd.errors.ParserError):
            raise disagree(DIFFERENCES, "not a readable table") from None
        rows = runs.copy()
        rows["repeat"] = rows["repeat"].astype(int)
        _, want = summarize(rows)
        key = ["controller", "minus", "metric"]
        if len(have) != len(want) or not set(key) <= set(have.columns):
            raise disagree(DIFFERENCES, f"{len(have)} rows, the runs give {len(want)}")
        merged = want.merge(have, on=key, how="left", suffixes=("", "_file"))
        for col in ("mean_difference", "ci_low", "ci_high"):
            if col + "_file" not in merged or not np.isclose(merged[col].to_numpy(float),
                                                            merged[col + "_file"].to_numpy(float), rtol=1e-9,
                                                            atol=1e-12, equal_nan=True).all():
                raise disagree(DIFFERENCES, f"its {col} is not what the runs give")


def write_compare_log(stage: Path, controller: str, trajectory: str, repeat: int, log) -> tuple[Path, str]:
    """One run's log into a compare folder (as the run finishes); its path and SHA-256."""
    from .logs import write_log

    path = Path(stage) / log_name(controller, trajectory, repeat)
    write_log(path, log.data, log.meta)
    return path, file_sha256(path)


def file_sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_compare(stage: Path, table, differences, settings: dict) -> None:
    """Write a compare folder's summaries into ``stage`` (each atomically), after its logs.

    ``table`` is the summary (run rows, then aggregate rows), ``differences`` the paired differences.
    """
    from .fileio import atomic_output

    stage = Path(stage)
    for name, writer in ((SUMMARY, lambda p: table.to_parquet(p, index=False)),
                         (SUMMARY_CSV, lambda p: table.to_csv(p, index=False)),
                         (DIFFERENCES, lambda p: differences.to_csv(p, index=False)),
                         (SETTINGS, lambda p: p.write_text(json.dumps(settings, indent=2, default=str)))):
        with atomic_output(stage / name) as tmp:
            writer(tmp)
    # last: the checksums of what report reads besides the logs (settings.json names the logs' own)
    sums = {name: file_sha256(stage / name) for name in MANIFEST_FILES}
    with atomic_output(stage / MANIFEST) as tmp:
        tmp.write_text(json.dumps(sums, indent=2) + "\n")


def _check_manifest(folder: Path, settings: dict) -> None:
    """The summaries and settings are as the compare wrote them (``sha256.json``); refused otherwise."""
    path = folder / MANIFEST
    if not path.is_file():
        if "seed_purpose" in settings:  # written by a compare that writes the manifest: it was removed
            raise InputError(f"{folder}: {MANIFEST} is missing, so its summaries cannot be checked{_HINT}")
        return  # a folder from before the manifest: its logs are still checked one by one
    try:
        sums = json.loads(path.read_text())
    except ValueError:
        raise InputError(f"{folder}: {MANIFEST} is damaged{_HINT}") from None
    for name in MANIFEST_FILES:
        if name in sums and (not (folder / name).is_file() or file_sha256(folder / name) != sums[name]):
            raise InputError(f"{folder}: {name} was changed after the compare wrote it (its SHA-256 differs from "
                             f"{MANIFEST}'s){_HINT}")


def read_summaries(folder: Path):
    """``(aggregate rows, differences)`` of one compare folder as data frames (None where a file is missing)."""
    import pandas as pd

    folder = Path(folder)
    s = pd.read_parquet(folder / SUMMARY) if (folder / SUMMARY).is_file() else None
    d = pd.read_csv(folder / DIFFERENCES) if (folder / DIFFERENCES).is_file() else None
    return (summary_rows(s).copy() if s is not None else None), d


# ---------------------------------------------------------------- sweep folders

SWEEP_SCHEMA = "asvctl.sweep/1"
SWEEP = "sweep.json"
RUNS_DIR = "runs"
EVAL_DIR = "eval"
RUN_MARKER = "sweep-run.json"
RUNS_CSV = "runs.csv"
TIMING = "timing.json"
#: written by a driver stopped with Ctrl-C: every run of the sweep ends at its next step
STOP_FILE = "stop-requested"


def is_sweep_folder(folder: Path) -> bool:
    return (Path(folder) / SWEEP).is_file()


def read_sweep(sweep_dir: Path) -> dict:
    """``sweep.json`` of a sweep folder, checked for its schema and run list."""
    from .fileio import read_json_file

    sweep_dir = Path(sweep_dir)
    d = read_json_file(sweep_dir / SWEEP, SWEEP)
    if not isinstance(d, dict) or d.get("schema") != SWEEP_SCHEMA or not isinstance(d.get("runs"), list):
        raise InputError(f"{sweep_dir}/{SWEEP} is not a sweep file (schema {SWEEP_SCHEMA}); rerun the sweep with "
                         "--force")
    return d


def run_state(run_dir: Path) -> tuple[str, int]:
    """``("done"|"failed"|"resume"|"new", episodes_done)`` of one run folder of a sweep."""
    run_dir = Path(run_dir)
    marker = run_dir / RUN_MARKER
    if marker.is_file():
        try:
            state = json.loads(marker.read_text()).get("state")
        except (ValueError, OSError, AttributeError):
            state = None
        if state in ("done", "failed"):
            return state, 0
    if (run_dir / CHECKPOINT).is_file():
        counters = read_counters(run_dir)
        return ("resume", int(counters["episodes"])) if counters is not None else ("new", 0)
    return "new", 0


def read_marker(run_dir: Path) -> dict:
    """A sweep run's end record (``sweep-run.json``), empty when there is none or it is damaged."""
    try:
        rec = json.loads((Path(run_dir) / RUN_MARKER).read_text())
    except (OSError, ValueError):
        return {}
    return rec if isinstance(rec, dict) else {}


def finished_policies(sweep_dir: str | Path) -> list[tuple[str, Path, str]]:
    """``(run id, policy.pt, group)`` of every finished run of a sweep folder, in grid order."""
    sweep_dir = Path(sweep_dir)
    spec = read_sweep(sweep_dir)
    out = []
    for r in spec["runs"]:
        run_dir = sweep_dir / RUNS_DIR / r["run_id"]
        if run_state(run_dir)[0] == "done" and (run_dir / POLICY).is_file():
            out.append((r["run_id"], run_dir / POLICY, r["group"]))
    return out
