"""Parquet trajectory logs (docs/conventions.md): schema, atomic writer, validating reader.

One row per control step. File-level metadata is JSON under the Parquet
key-value key ``asvctl`` (schema ``asvctl.log/1``), readable with plain
pyarrow: ``json.loads(pq.read_schema(path).metadata[b"asvctl"])``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from .errors import LogFormatError
from .fileio import atomic_output

LOG_SCHEMA = "asvctl.log/1"
META_KEY = b"asvctl"
STATE = ["x", "y", "psi", "u", "v", "r"]
THRUST = ["f1", "f2", "f3", "f4"]
REQUIRED = ["t", *STATE, *THRUST]
REF = [f"{c}_ref" for c in STATE]
MEAS = [f"{c}_meas" for c in STATE]
#: the state estimate the controller was given (``--estimator ekf``)
EST = [f"{c}_est" for c in STATE]
ENV = ["tau_env_x", "tau_env_y", "tau_env_n", "current_u", "current_v"]
#: columns `identify` needs from a real vessel's log
IDENTIFY_REQUIRED = ["t", "u", "v", "r", *THRUST]


@dataclass
class Log:
    """A trajectory log: the per-step table and the file-level metadata."""

    data: pd.DataFrame
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None


def to_field_log(log: Log) -> Log:
    """The log as a boat would have written it: the measured states in ``x..r``, no true state,
    no disturbance columns (wind/wave force, current). ``meta["field_log"]`` says so."""
    d = log.data.copy()
    if all(c in d for c in MEAS):
        for s, m in zip(STATE, MEAS):
            d[s] = d[m]
    d = d.drop(columns=[c for c in (*MEAS, *ENV) if c in d])
    meta = {**log.meta, "field_log": True}
    for key in ("plant", "vessel", "plant_file", "vessel_file"):  # what a boat's own log does not know
        meta.pop(key, None)
    return Log(d, meta, log.path)


def validate(df: pd.DataFrame, required: Iterable[str] = REQUIRED, source: str = "log",
             allow_nan: bool = False) -> None:
    """Raise :class:`LogFormatError` naming every missing/non-numeric column, bad time stamp or NaN row."""
    required = list(required)
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise LogFormatError(f"{source}: missing required column(s) {', '.join(missing)}")
    numeric_cols = [c for c in df.columns if c != "solver_status"]
    bad = [c for c in numeric_cols if not pd.api.types.is_numeric_dtype(df[c]) or pd.api.types.is_bool_dtype(df[c])]
    if bad:
        raise LogFormatError(f"{source}: column(s) {', '.join(bad)} must be numeric")
    values = df[numeric_cols].to_numpy(dtype=float)
    if not allow_nan:
        nan_rows = np.flatnonzero(np.isnan(values).any(axis=1))
        if nan_rows.size:
            shown = ", ".join(str(i) for i in nan_rows[:5]) + (" ..." if nan_rows.size > 5 else "")
            raise LogFormatError(f"{source}: NaN values in {nan_rows.size} row(s) (rows {shown})")
    inf_rows = np.flatnonzero(np.isinf(values).any(axis=1))
    if inf_rows.size:
        shown = ", ".join(str(i) for i in inf_rows[:5]) + (" ..." if inf_rows.size > 5 else "")
        raise LogFormatError(f"{source}: infinite values in {inf_rows.size} row(s) (rows {shown}); "
                             "drop or fix those rows")
    if "t" in df.columns and len(df) > 1:
        t = df["t"].to_numpy(dtype=float)
        d = np.diff(t)
        bad_t = np.flatnonzero(~(d > 0))
        if bad_t.size:
            i = int(bad_t[0]) + 1
            raise LogFormatError(f"{source}: time column t is not strictly increasing at row {i} "
                                 f"(t={t[i - 1]:g} then {t[i]:g}); sort the log or drop duplicate rows")


def make_meta(**fields: Any) -> dict[str, Any]:
    """Metadata block with schema, asvctl version and creation time filled in."""
    from . import __version__

    return {"schema": LOG_SCHEMA, "asvctl_version": __version__,
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"), **fields}


def write_log(path: str | os.PathLike, data: pd.DataFrame, meta: dict[str, Any] | None = None) -> Path:
    """Validate and write a log atomically (temporary file, then rename)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    validate(data, source=str(path))
    meta = dict(meta or make_meta())
    meta.setdefault("schema", LOG_SCHEMA)
    table = pa.Table.from_pandas(data, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), META_KEY: json.dumps(meta).encode()})
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_log(path: str | os.PathLike, required: Iterable[str] = REQUIRED, allow_nan: bool = False) -> Log:
    """Read and validate a log; ``required`` names the columns the caller needs."""
    import pyarrow.parquet as pq

    path = Path(path)
    if path.is_dir():
        raise LogFormatError(f"log file {path} is a folder; pass the Parquet files in it (e.g. {path}/*.parquet)")
    if not path.is_file():
        from .fileio import not_a_file

        raise LogFormatError(f"log file {path} {not_a_file(path)}")
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises several types for a non-Parquet file
        raise LogFormatError(f"{path} is not a readable Parquet file ({type(exc).__name__})") from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    meta: dict[str, Any] = {}
    if raw is not None:
        from .fileio import loads_bounded

        try:
            meta = loads_bounded(raw, allow_nan=True)
        except (ValueError, UnicodeDecodeError):
            raise LogFormatError(f"{path}: the 'asvctl' metadata block is not valid JSON") from None
        if not isinstance(meta, dict):
            raise LogFormatError(f"{path}: the 'asvctl' metadata block is a {type(meta).__name__}, not a table; "
                                 "rewrite the log with asvctl")
        if meta.get("schema") != LOG_SCHEMA:
            raise LogFormatError(f"{path}: metadata schema {meta.get('schema')!r} is not {LOG_SCHEMA}")
    df = table.to_pandas()
    validate(df, required, source=str(path), allow_nan=allow_nan)
    return Log(df, meta, path)
