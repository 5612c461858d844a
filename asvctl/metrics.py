"""Tracking metrics of one run and the summary of many (docs/results.md names each figure).

Lowest of the evaluation layer: a function of a log's table, and the aggregate rows and paired
differences of a table of runs (:mod:`asvctl.stats`). Nothing here runs a simulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .logs import THRUST
from .model import wrap_angle

#: the corridor a run must stay in (the training episodes end beyond it too)
CORRIDOR_M = 1.0


@dataclass(frozen=True)
class Metrics:
    """Tracking figures of one run.

    mean_error : mean of e_p(t) = |p - p_d| [m] (the paper's average tracking error)
    rmse : sqrt(mean e_p^2) [m]
    heading_rmse : sqrt(mean wrap(psi - psi_d)^2) [rad]
    e_ave : sqrt(mean_t sum_i |f_i|) [N] (the paper's energy figure)
    compute_median_s, compute_p99_s : controller time per step [s]
    max_error : max of e_p(t) [m]
    frac_beyond_half_m : fraction of the time with e_p > 0.5 m
    left_corridor : 1.0 when the run left the 1 m corridor (e_p > 1 m at some time), else 0.0
        (a float, so the mean over runs is the failure rate)
    """

    mean_error: float
    rmse: float
    heading_rmse: float
    e_ave: float
    compute_median_s: float
    compute_p99_s: float
    max_error: float = 0.0
    frac_beyond_half_m: float = 0.0
    left_corridor: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def metrics(df: pd.DataFrame, t_start: float = 0.0) -> Metrics:
    """Metrics of a tracking log (rows with ``t >= t_start``)."""
    d = df[df["t"] >= t_start - 1e-9]
    ep = np.hypot(d["x"] - d["x_ref"], d["y"] - d["y_ref"]).to_numpy()
    eh = wrap_angle((d["psi"] - d["psi_ref"]).to_numpy())
    f = d[THRUST].to_numpy()
    ct = d["compute_time_s"].to_numpy() if "compute_time_s" in d else np.zeros(len(d))
    return Metrics(float(ep.mean()), float(np.sqrt((ep ** 2).mean())), float(np.sqrt((eh ** 2).mean())),
                   float(np.sqrt(np.abs(f).sum(1).mean())), float(np.median(ct)), float(np.percentile(ct, 99)),
                   float(ep.max()), float((ep > 0.5).mean()), float(ep.max() > CORRIDOR_M))


SUMMARY_METRICS = ("mean_error", "rmse", "heading_rmse", "e_ave", "compute_median_s", "compute_p99_s", "max_error",
                   "frac_beyond_half_m", "left_corridor")


#: the metrics whose means carry an interval in compare summaries
INTERVAL_METRICS = ("mean_error", "e_ave")


def group_samples(runs: pd.DataFrame, group: str, key: str) -> np.ndarray:
    """``key`` of every run of ``group``: one row per member controller (training seed), one column per repeat."""
    members = runs[runs.group == group]
    table = members.pivot_table(index="controller", columns="repeat", values=key, sort=False)
    return table.to_numpy(dtype=float)


def summarize(runs: pd.DataFrame, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Aggregate rows and the differences table of a compare's per-run rows (see :func:`compare`).

    One ``aggregate`` row per controller (mean over repeats, interval over repeats); one ``pooled``
    row per group of several controllers (the policies of several training seeds: mean over
    seeds x repeats, interval over the seeds' means, see :func:`asvctl.stats.pooled_interval`).
    Differences: every group minus the first, paired by repeat (:func:`asvctl.stats.group_difference`).
    """
    from .stats import group_difference, mean_interval, pooled_interval

    if "group" not in runs:
        runs = runs.assign(group=runs.controller)
    metrics_ = list(SUMMARY_METRICS)
    agg = runs.groupby("controller", sort=False)[metrics_].mean().reset_index()
    agg.insert(1, "group", [runs.loc[runs.controller == c, "group"].iloc[0] for c in agg.controller])
    agg.insert(2, "repeat", "aggregate")
    agg.insert(3, "seed", -1)
    agg.insert(4, "members", 1)
    for key in INTERVAL_METRICS:
        cis = [mean_interval(runs.loc[runs.controller == c, key], seed) for c in agg.controller]
        agg[f"{key}_ci_low"] = [ci.low for ci in cis]
        agg[f"{key}_ci_high"] = [ci.high for ci in cis]
    order = list(dict.fromkeys(runs.group))
    pooled = []
    for g in order:
        members = runs.loc[runs.group == g, "controller"].unique()
        if len(members) < 2:
            continue
        row = {"controller": g, "group": g, "repeat": "pooled", "seed": -1, "members": len(members),
               **runs.loc[runs.group == g, metrics_].mean().to_dict()}
        for key in INTERVAL_METRICS:
            ci = pooled_interval(group_samples(runs, g, key), seed)
            row[f"{key}_ci_low"], row[f"{key}_ci_high"] = ci.low, ci.high
        pooled.append(row)
    if pooled:
        agg = pd.concat([agg, pd.DataFrame(pooled)], ignore_index=True)
    rows = []
    first = order[0]
    for g in order[1:]:
        for key in INTERVAL_METRICS:
            a, b = group_samples(runs, g, key), group_samples(runs, first, key)
            d = group_difference(a, b, seed)
            rows.append({"controller": g, "minus": first, "metric": key, "mean_difference": d.mean,
                         "ci_low": d.low, "ci_high": d.high, "excludes_zero": d.excludes_zero,
                         "repeats": a.shape[1], "seeds": max(a.shape[0], b.shape[0])})
    cols = ["controller", "minus", "metric", "mean_difference", "ci_low", "ci_high", "excludes_zero", "repeats",
            "seeds"]
    return agg, pd.DataFrame(rows, columns=cols)
