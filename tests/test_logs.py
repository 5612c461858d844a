"""Parquet logs: lossless round trip, validation messages, atomic writes."""

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from asvctl.errors import LogFormatError
from asvctl.logs import IDENTIFY_REQUIRED, make_meta, read_log, write_log


def _frame(n=20):
    rng = np.random.default_rng(0)
    cols = {"t": np.arange(n) * 0.1}
    for c in ["x", "y", "psi", "u", "v", "r", "f1", "f2", "f3", "f4"]:
        cols[c] = rng.normal(size=n)
    cols["solver_status"] = ["ok"] * n
    return pd.DataFrame(cols)


def test_round_trip_is_lossless(tmp_path):
    df = _frame()
    meta = make_meta(seed=7, controller={"name": "pid"})
    write_log(tmp_path / "a.parquet", df, meta)
    log = read_log(tmp_path / "a.parquet")
    pd.testing.assert_frame_equal(log.data, df)
    assert log.meta == meta
    # readable without asvctl
    raw = json.loads(pq.read_schema(tmp_path / "a.parquet").metadata[b"asvctl"])
    assert raw["seed"] == 7 and raw["schema"] == "asvctl.log/1"


def _write_raw(path, df):
    df.to_parquet(path, index=False)


def test_missing_columns_are_named(tmp_path):
    _write_raw(tmp_path / "a.parquet", _frame().drop(columns=["u", "f3"]))
    with pytest.raises(LogFormatError, match=r"missing required column\(s\) u, f3$"):
        read_log(tmp_path / "a.parquet")
    # identify needs fewer columns: a log without x, y, psi is fine for it
    _write_raw(tmp_path / "b.parquet", _frame().drop(columns=["x", "y", "psi"]))
    assert len(read_log(tmp_path / "b.parquet", required=IDENTIFY_REQUIRED).data) == 20


def test_non_numeric_column(tmp_path):
    df = _frame()
    df["v"] = ["a"] * len(df)
    _write_raw(tmp_path / "a.parquet", df)
    with pytest.raises(LogFormatError, match=r"column\(s\) v must be numeric"):
        read_log(tmp_path / "a.parquet")


def test_non_increasing_time(tmp_path):
    df = _frame()
    df.loc[5, "t"] = df.loc[4, "t"]
    _write_raw(tmp_path / "a.parquet", df)
    with pytest.raises(LogFormatError, match="time column t is not strictly increasing at row 5"):
        read_log(tmp_path / "a.parquet")


def test_nan_rows_are_named(tmp_path):
    df = _frame()
    df.loc[[3, 11], "r"] = np.nan
    _write_raw(tmp_path / "a.parquet", df)
    with pytest.raises(LogFormatError, match=r"NaN values in 2 row\(s\) \(rows 3, 11\)"):
        read_log(tmp_path / "a.parquet")


def test_not_a_parquet_file(tmp_path):
    (tmp_path / "a.parquet").write_text("hello")
    with pytest.raises(LogFormatError, match="is not a readable Parquet file"):
        read_log(tmp_path / "a.parquet")
    with pytest.raises(LogFormatError, match="does not exist"):
        read_log(tmp_path / "none.parquet")


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    def boom(table, where, **kw):
        with open(where, "wb") as fh:
            fh.write(b"PAR1 partial")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", boom)
    with pytest.raises(OSError, match="disk full"):
        write_log(tmp_path / "a.parquet", _frame())
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_invalid_data(tmp_path):
    df = _frame()
    df.loc[2, "x"] = np.nan
    with pytest.raises(LogFormatError, match="NaN values"):
        write_log(tmp_path / "a.parquet", df)
    assert list(tmp_path.iterdir()) == []
