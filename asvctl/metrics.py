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
#: thrust content above this frequency is not tracking: the trajectories' own content lies below 0.1 Hz
#: (docs/metrics.md)
CHATTER_HZ = 0.2
#: a run chatters when the RMS of its thrusts' content above CHATTER_HZ exceeds this share of f_max
CHATTER_SHARE = 0.25
#: the Roboat's f_max [N], for a log that does not say its plant's
DEFAULT_F_MAX = 6.0


@dataclass(frozen=True)
class Metrics:
    """Tracking figures of one run.

    mean_error : mean of e_p(t) = |p - p_d| [m] (the paper's average tracking error)
    rmse : sqrt(mean e_p^2) [m]
    heading_rmse : sqrt(mean wrap(psi - psi_d)^2) [rad]
    e_ave : sqrt(mean_t sum_i |f_i|) [sqrt(N)] (the paper's energy figure: the square root of the mean thrust,
        which halves relative differences)
    compute_median_s, compute_p99_s : controller time per step [s]
    max_error : max of e_p(t) [m]
    frac_beyond_half_m : fraction of the time with e_p > 0.5 m
    left_corridor : 1.0 when the run left the 1 m corridor (e_p > 1 m at some time), else 0.0
        (a float, so the mean over runs is the failure rate)
    mean_thrust : mean_t sum_i |f_i| [N] (what E_ave is the square root of)
    thrust_rate : mean over steps of sum_i |f_i(k) - f_i(k-1)| [N per step] (wear, noise, chatter)
    power : mean_t sum_i |f_i|^(3/2) [N^1.5] (a power proxy: momentum theory gives P ~ T^(3/2))
    hf_thrust : RMS of the thrusts' content above CHATTER_HZ, mean over the thrusters [N]: what the thrusters
        do beyond following the trajectory (answering noise, waves, or a limit cycle)
    chatter : 1.0 when hf_thrust exceeds CHATTER_SHARE x f_max, else 0.0 (the mean over runs is the share of
        chattering runs)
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
    mean_thrust: float = 0.0
    thrust_rate: float = 0.0
    power: float = 0.0
    hf_thrust: float = 0.0
    chatter: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def log_metrics(log, t_start: float = 0.0) -> Metrics:
    """:func:`metrics` of a :class:`asvctl.logs.Log`, its chatter judged against its plant's f_max."""
    plant = (log.meta or {}).get("plant")
    f_max = plant.get("f_max") if isinstance(plant, dict) else None
    return metrics(log.data, t_start, float(f_max) if isinstance(f_max, (int, float)) else DEFAULT_F_MAX)


def metrics(df: pd.DataFrame, t_start: float = 0.0, f_max: float = DEFAULT_F_MAX) -> Metrics:
    """Metrics of a tracking log's table (rows with ``t >= t_start``); ``f_max`` is the plant's, for the chatter
    flag."""
    d = df[df["t"] >= t_start - 1e-9]
    ep = np.hypot(d["x"] - d["x_ref"], d["y"] - d["y_ref"]).to_numpy()
    eh = wrap_angle((d["psi"] - d["psi_ref"]).to_numpy())
    f = d[THRUST].to_numpy()
    ct = d["compute_time_s"].to_numpy() if "compute_time_s" in d else np.zeros(len(d))
    dt = float(np.median(np.diff(d["t"].to_numpy()))) if len(d) > 1 else 0.1
    absf = np.abs(f)
    hf = hf_thrust(f, dt)
    return Metrics(float(ep.mean()), float(np.sqrt((ep ** 2).mean())), float(np.sqrt((eh ** 2).mean())),
                   float(np.sqrt(absf.sum(1).mean())), float(np.median(ct)), float(np.percentile(ct, 99)),
                   float(ep.max()), float((ep > 0.5).mean()), float(ep.max() > CORRIDOR_M),
                   float(absf.sum(1).mean()), float(np.abs(np.diff(f, axis=0)).sum(1).mean()) if len(f) > 1 else 0.0,
                   float((absf ** 1.5).sum(1).mean()), hf, float(hf > CHATTER_SHARE * f_max))


def hf_thrust(f: np.ndarray, dt: float) -> float:
    """RMS of the thrusts' content above :data:`CHATTER_HZ` (FFT high-pass), mean over the thrusters [N]."""
    f = np.asarray(f, dtype=float)
    if len(f) < 8 or dt <= 0:
        return 0.0
    spec = np.fft.rfft(f - f.mean(axis=0), axis=0)
    spec[np.fft.rfftfreq(len(f), dt) <= CHATTER_HZ] = 0.0
    high = np.fft.irfft(spec, n=len(f), axis=0)
    return float(np.sqrt((high ** 2).mean(axis=0)).mean())


SUMMARY_METRICS = ("mean_error", "rmse", "heading_rmse", "e_ave", "compute_median_s", "compute_p99_s", "max_error",
                   "frac_beyond_half_m", "left_corridor", "mean_thrust", "thrust_rate", "power", "hf_thrust", "chatter")


#: the metrics whose means carry an interval in compare summaries
INTERVAL_METRICS = ("mean_error", "e_ave", "mean_thrust", "thrust_rate", "power")


def group_samples(runs: pd.DataFrame, group: str, key: str) -> np.ndarray:
    """``key`` of every run of ``group``: one row per member controller (training seed), one column per repeat."""
    members = runs[runs.group == group]
    r, rows = pd.factorize(members.controller, sort=False)  # codes in order of appearance, as pivot_table's
    c, cols = pd.factorize(members.repeat, sort=False)
    total = np.zeros((len(rows), len(cols)))
    count = np.zeros((len(rows), len(cols)))
    np.add.at(total, (r, c), members[key].to_numpy(dtype=float))
    np.add.at(count, (r, c), 1.0)
    with np.errstate(invalid="ignore"):
        return total / np.where(count > 0, count, np.nan)  # a pivot table's mean; NaN where a run is missing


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
    agg["ci_n"] = [ci.n for ci in cis]  # every interval of a row rests on the same n and method
    agg["ci_method"] = [ci.method for ci in cis]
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
        row["ci_n"], row["ci_method"] = ci.n, f"{ci.method} over the seeds' means"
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
                         "repeats": a.shape[1], "seeds": max(a.shape[0], b.shape[0]), "ci_n": d.n,
                         "ci_method": "paired t" if d.method == "Student t" else d.method})
    cols = ["controller", "minus", "metric", "mean_difference", "ci_low", "ci_high", "excludes_zero", "repeats",
            "seeds", "ci_n", "ci_method"]
    return agg, pd.DataFrame(rows, columns=cols)


#: criteria a verdict may rank by (lower is better for each); ``compare --criterion``
CRITERIA = ("mean_error", "rmse", "max_error", "mean_thrust", "e_ave", "thrust_rate", "power", "heading_rmse")
#: how the criteria read in a sentence
CRITERION_NAMES = {"mean_error": "mean error", "rmse": "RMSE", "max_error": "max error", "mean_thrust": "mean thrust",
                   "e_ave": "E_ave", "thrust_rate": "thrust rate", "power": "power proxy",
                   "heading_rmse": "heading RMSE"}
#: the two axes of the Pareto front: tracking against effort
PARETO_AXES = ("mean_error", "mean_thrust")


@dataclass(frozen=True)
class Verdict:
    """Which controller (or group of training seeds) to deploy by ``criterion``, and which it cannot be told from.

    best : the lowest mean of ``criterion`` among those that stayed in the 1 m corridor in every run (among
        all when none did: then ``deployable`` is False and the verdict says to deploy none)
    ties : the others whose paired difference to ``best`` has a 95 % interval that includes 0
    pareto : the non-dominated ones in (mean error, mean thrust): none other is at least as good on both
    n, method : what the intervals rest on
    left_corridor : those that left the corridor in at least one run (never ``best`` while one stayed in)
    cheaper : the others on the Pareto front that spend less mean thrust than ``best`` (the paired difference's
        interval excluding 0), each as (name, its thrust's fraction below best's, its criterion's fraction above
        best's): the trade-off a ranking by one criterion leaves out (none when ranking by mean thrust)
    """

    criterion: str
    best: str
    ties: tuple[str, ...]
    pareto: tuple[str, ...]
    n: int
    method: str
    left_corridor: tuple[str, ...] = ()
    identical_repeats: bool = False  # every controller's repeats gave the same figure: nothing random in them
    cheaper: tuple[tuple[str, float, float], ...] = ()

    @property
    def deployable(self) -> bool:
        return self.best not in self.left_corridor

    def as_dict(self) -> dict:
        return {"criterion": self.criterion, "best": self.best, "ties": list(self.ties), "pareto": list(self.pareto),
                "n": self.n, "method": self.method, "left_corridor": list(self.left_corridor),
                "deployable": self.deployable,
                "cheaper": [{"name": c, "thrust_below": t, "criterion_above": e} for c, t, e in self.cheaper]}

    def lines(self, short: dict | None = None) -> list[str]:
        name = (lambda c: (short or {}).get(c, c))
        by = f"verdict by {CRITERION_NAMES.get(self.criterion, self.criterion)} (lower is better)"
        if not self.deployable:
            lines = [f"{by}: deploy none: every controller left the {CORRIDOR_M:g} m corridor in at least one run "
                     f"(the lowest: {name(self.best)})"]
        else:
            lines = [f"{by}: deploy {name(self.best)}"]
            if self.left_corridor:
                lines.append(f"  left the {CORRIDOR_M:g} m corridor in at least one run, so not chosen: "
                             f"{', '.join(name(c) for c in self.left_corridor)}")
        if not self.deployable or (self.n == 0 and self.left_corridor):
            pass  # no candidate to compare with: none is fit to deploy, or the rest left the corridor (named above)
        elif self.n < 2:
            lines.append("  one repeat: no interval, so no controller can be told apart from it; run --repeats 2 "
                         "or more (10 cost about a second each per controller)")
        elif self.ties:
            lines.append(f"  cannot be told apart from it ({self.method} interval of the paired difference includes "
                         f"0, n = {self.n}): {', '.join(name(t) for t in self.ties)}")
        else:
            lines.append(f"  every other controller is worse ({self.method} interval of the paired difference "
                         f"excludes 0, n = {self.n})")
        if self.identical_repeats and self.n >= 2:
            lines.append("  the repeats are identical (nothing random in this setting: no noise, no disturbance), so "
                         "the intervals have no width and any difference, however small, is exact")
        lines.append(f"  Pareto front of mean error vs mean thrust: {', '.join(name(p) for p in self.pareto)}")
        if self.cheaper and self.deployable:
            what = CRITERION_NAMES.get(self.criterion, self.criterion)
            lines.append(f"  on the front at less thrust than {name(self.best)} (interval excluding 0): " + "; ".join(
                f"{name(c)} ({100 * t:.1f} % less mean thrust, {100 * e:.1f} % more {what})"
                for c, t, e in self.cheaper) + "; weigh it, or rank by --criterion mean_thrust")
        return lines

    def text(self, short: dict | None = None) -> str:
        return "\n".join(self.lines(short))


def check_criterion(criterion: str) -> str:
    from .errors import InputError

    if criterion not in CRITERIA:
        raise InputError(f"unknown criterion '{criterion}'; use one of {', '.join(CRITERIA)}", argument="criterion")
    return criterion


def verdict(runs: pd.DataFrame, criterion: str = "mean_error") -> Verdict | None:
    """The verdict over a compare's per-run rows (groups of training seeds pooled); None for one controller."""
    from .stats import group_difference

    check_criterion(criterion)
    if "group" not in runs:
        runs = runs.assign(group=runs.controller)
    groups = list(dict.fromkeys(runs.group))
    if len(groups) < 2 or criterion not in runs:
        return None
    means = {g: float(runs.loc[runs.group == g, criterion].mean()) for g in groups}
    left = [g for g in groups if float(runs.loc[runs.group == g, "left_corridor"].max()) > 0] \
        if "left_corridor" in runs else []
    stayed = [g for g in groups if g not in left]
    best = min(stayed or groups, key=lambda g: means[g])
    ties, n, method = [], 0, ""
    for g in groups:
        if g == best or (stayed and g in left):  # one that left the corridor is no candidate to tie with
            continue
        d = group_difference(group_samples(runs, g, criterion), group_samples(runs, best, criterion))
        n, method = d.n, d.method
        if not d.excludes_zero:
            ties.append(g)
    axes = [a for a in PARETO_AXES if a in runs]
    point = {g: [float(runs.loc[runs.group == g, a].mean()) for a in axes] for g in groups}
    pareto = [g for g in groups if not any(all(q <= p for q, p in zip(point[h], point[g])) and point[h] != point[g]
                                           for h in groups if h != g)]
    identical = all(np.ptp(v[np.isfinite(v)]) == 0 for g in groups
                    for v in [group_samples(runs, g, criterion).ravel()] if np.isfinite(v).sum() > 1)
    cheaper = []
    if criterion != "mean_thrust" and "mean_thrust" in runs and means[best] > 0:
        thrust = {g: float(runs.loc[runs.group == g, "mean_thrust"].mean()) for g in groups}
        for g in pareto:
            if g == best or g in left or thrust[g] >= thrust[best]:
                continue
            d = group_difference(group_samples(runs, best, "mean_thrust"), group_samples(runs, g, "mean_thrust"))
            if d.excludes_zero:
                cheaper.append((g, 1.0 - thrust[g] / thrust[best], means[g] / means[best] - 1.0))
    return Verdict(criterion, best, tuple(ties), tuple(pareto), n, method, tuple(left), identical, tuple(cheaper))
