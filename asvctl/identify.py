"""Least-squares identification of M and D from Parquet logs (docs/identification.md).

Unknowns ``theta = (m11, m22, m33, d11, d22, d33)``, with ``model="quadratic"`` also the
quadratic drags ``(dq11, dq22, dq33)``, and, when the logs reverse the thrusters enough, the
reverse-thrust efficiency ``e``; ``a``, ``b`` (hence B) are known. Two stages:

1. **Equation error.** Velocities are differentiated with a Savitzky–Golay filter, and every
   other signal is passed through the *same* smoothing filter, so the model
   ``M nu_dot + C(nu) nu_r + D nu_r (+ Dq |nu_r| nu_r) = B (f+ + e f-) + b_s`` stays consistent
   after filtering. It is linear in the unknowns: one least-squares solve. ``b_s`` is a
   constant body-frame **bias force per segment** (``bias=True``): what wind, waves and an
   unlogged current add slowly; it is projected out (every regressor demeaned within its segment).
2. **Simulation error** (``method="simulation"``, default). The body-velocity model is simulated
   (RK4, thrust held per step) over the segments, each from its own estimated initial velocity and
   with its own bias force (multiple shooting), and ``scipy.optimize.least_squares`` minimises the
   velocity error, starting from stage 1.

The input delay (actuation plus measurement delay, whole steps 0..``max_delay``) is chosen by the
stage-1 residual. Standard errors are **cluster-robust** (sandwich with the segments as clusters),
so residuals correlated in time within a segment (waves, a slowly changing wind) do not make them
too small. A vessel log from ``asvctl track`` uses its measured columns ``u_meas, v_meas,
r_meas`` when present (``measured="auto"``), as a boat's log would.

Each file is its own set of segments: nothing is differentiated or simulated across a file
boundary or a gap in ``t``. The last ``validation_fraction`` of each file is held out for the
normalised RMSE per channel; ``model="auto"`` keeps quadratic drag only when it is significant
and lowers that.
"""

from __future__ import annotations

import ctypes
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .errors import IdentificationError, InputError
from .logs import IDENTIFY_REQUIRED, read_log
from .model import VesselParams

THETA_NAMES = ("m11", "m22", "m33", "d11", "d22", "d33")
QUAD_NAMES = ("dq11", "dq22", "dq33")
CHANNELS = ("u", "v", "r")
MIN_ROWS = 300  # 30 s at 10 Hz for estimation
MAX_CONDITION = 1e4
POOR_NRMSE = 0.3  # held-out NRMSE above which the fit is reported as poor (good fits of noisy logs here: below 0.2)
MODELS = ("linear", "quadratic", "auto")
#: the fitting methods and the choices of which velocity columns to use
METHODS = ("equation", "simulation")
MEASURED = ("auto", "yes", "no")
LAGS = ("auto", "yes", "no")
REVERSE_MIN_SHARE = 0.1  # reverse efficiency is estimated when reverse thrust carries this share of |f|
CLEAN_RESIDUAL = 0.05  # relative stage-1 residual of noise-free, undisturbed logs (0.02-0.045 here; noisy: > 0.2)
MAX_LAG = 3.0  # [s]: the largest thrust lag a fit may find (a 0.9 m boat's thrusters settle in 0.1-0.5 s)
FD_STEP = 1.5e-8  # relative forward-difference step of the simulation-error Jacobian (about sqrt(machine eps))
LAG_GAIN = 0.01  # a thrust lag is kept when it lowers the held-out simulation error by 1 %
JACKKNIFE = True  # delete-one-segment jackknife standard errors (docs/identification.md), not the sandwich
STRUCTURE_TOL = 0.05  # other (delay, lag) structures this close in held-out error widen the intervals
DEFAULT_MAX_DELAY = 4  # the input delays tried [steps]: 0.4 s at 10 Hz
ADEQUACY_GAIN = 0.05  # a ruled-out richer structure that lowers the held-out NRMSE by 5 % means a wrong one
QUAD_GAIN = 0.01  # model="auto": quadratic drag kept when significant and it lowers the worst held-out NRMSE by 1 %


@dataclass
class Piece:
    """A contiguous stretch of one file (no gaps)."""

    t: np.ndarray
    nu: np.ndarray  # (n, 3) logged u, v, r
    f: np.ndarray  # (n, 4)
    cur: np.ndarray | None  # (n, 2) body-frame current, or None


@dataclass
class IdentificationResult:
    """Outcome of :func:`identify`.

    Attributes
    ----------
    params : VesselParams
        The identified vessel (a, b, f_max as given; quadratic drag, reverse efficiency and the
        input delay, as ``actuation_delay``, where estimated).
    theta, stderr : ndarray (6,)
        M and D estimates and their (cluster-robust) standard errors, in ``THETA_NAMES`` order.
    theta_equation : ndarray (6,)
        The equation-error (stage 1) estimate.
    extra : dict
        The other estimates with their standard errors: ``dq11..dq33``, ``reverse_efficiency``.
    nrmse : dict
        Held-out normalised RMSE (RMSE / std of the channel) of the simulated u, v, r.
    condition_number : float
        Of the column-scaled equation-error regressor (bias projected out).
    """

    params: VesselParams
    theta: np.ndarray
    stderr: np.ndarray
    theta_equation: np.ndarray
    nrmse: dict[str, float]
    condition_number: float
    method: str
    files: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    extra: dict[str, tuple[float, float]] = field(default_factory=dict)
    model: str = "linear"
    delay_steps: int = 0
    bias: bool = True
    measured: bool = False
    #: the held-out NRMSE with the measurement noise (which no model can explain) taken out: the poor-fit test's
    nrmse_after_noise: dict[str, float] = field(default_factory=dict)
    #: per actuator effect (thrust_lag, input_delay, dead_band, reverse_efficiency, measurement_delay): its status
    #: (estimated, not distinguishable from neutral, not identifiable), estimate, interval and reason
    actuator: dict[str, dict] = field(default_factory=dict)
    #: the (delay, lag) structures tried, each with its held-out multi-step simulation error (``Candidate.heldout``)
    structures: list[dict] = field(default_factory=list)
    #: per estimated parameter: the estimation log [s] its 95 % interval needs to reach the target width
    log_needed: dict[str, dict] = field(default_factory=dict)
    #: the residual model (``residual="mlp"``): status (kept, not kept, refused: unstable), held-out errors, fit
    residual: dict[str, Any] = field(default_factory=dict)
    #: the segments the standard errors cluster over, and the 95 % intervals' factor: ``estimate +- factor * se``
    #: (Student t with ``clusters - 1`` degrees of freedom)
    clusters: int = 0
    interval_factor: float = 1.96

    def intervals(self) -> dict[str, tuple[float, float]]:
        """The 95 % interval of every estimate (M, D and the extra ones), within the values the quantity can take
        (masses, drags and a lag at least 0, a reverse efficiency of at most 1: as the actuator record's)."""
        z = self.interval_factor
        pairs = list(zip(THETA_NAMES, self.theta, self.stderr)) + [(k, v, se) for k, (v, se) in self.extra.items()]
        low = {"thrust_lag": 0.0, "reverse_efficiency": 0.0, **{n: 0.0 for n in (*THETA_NAMES, *QUAD_NAMES)}}
        high = {"reverse_efficiency": 1.0}
        return {k: (float(max(v - z * se, low.get(k, -math.inf))), float(min(v + z * se, high.get(k, math.inf))))
                for k, v, se in pairs}

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "model": self.model,
            "bias_per_segment": self.bias,
            "measured_columns": self.measured,
            "delay_steps": self.delay_steps,
            "estimates": dict(zip(THETA_NAMES, map(float, self.theta))),
            "standard_errors": dict(zip(THETA_NAMES, map(float, self.stderr))),
            "standard_errors_kind": ("delete-one-segment jackknife (segments as clusters), widened to cover the "
                                     "(delay, lag) structures within 5 % of the chosen one's held-out error"),
            "clusters": self.clusters,
            "interval_95_factor": self.interval_factor,
            "interval_95_factor_note": "Student t with clusters - 1 degrees of freedom: estimate +- factor * se, "
                                       "within the quantity's range (masses, drags, lag >= 0; reverse efficiency <= 1)",
            "intervals_95": {k: list(v) for k, v in self.intervals().items()},
            "extra_estimates": {k: {"estimate": float(v), "standard_error": float(se)}
                                for k, (v, se) in self.extra.items()},
            "equation_error_estimates": dict(zip(THETA_NAMES, map(float, self.theta_equation))),
            "validation_nrmse": self.nrmse,
            "validation_nrmse_after_noise": self.nrmse_after_noise,
            "condition_number": self.condition_number,
            "files": self.files,
            "notes": self.notes,
            # what the vessel file's numbers are: estimated from the logs, given, or not identifiable here
            "estimated": [*THETA_NAMES, *(k for k in self.extra if k in QUAD_NAMES),
                          *(k for k, v in self.actuator.items() if v["status"] == "estimated" and k != "input_delay"),
                          "actuation_delay"],
            "assumed": {k: getattr(self.params, k) for k in ("a", "b", "f_max", "length", "beam", "mass")},
            "assumed_note": "a, b and f_max are the identify options; length, beam and mass are defaults, not measured",
            "not_identified": [k for k, v in self.actuator.items() if v["status"] != "estimated"],
            "not_identified_note": "written at their neutral values; actuator says why for each",
            "actuator": self.actuator,
            "log_needed": self.log_needed,
            **({"residual": self.residual} if self.residual else {}),
            "structure": {"drag": self.model, "delay_steps": self.delay_steps,
                          "thrust_lag": self.actuator.get("thrust_lag", {}).get("status") == "estimated",
                          "selected_by": "held-out multi-step simulation error (10 s segments, parameters frozen, "
                                         "each segment's initial velocity and bias force refitted)",
                          "candidates": self.structures},
        }


def _split(t: np.ndarray) -> list[slice]:
    """Contiguous slices of ``t`` broken where a step is over 1.5x the median step."""
    d = np.diff(t)
    if d.size == 0:
        return [slice(0, len(t))]
    breaks = np.flatnonzero(d > 1.5 * np.median(d)) + 1
    edges = [0, *breaks.tolist(), len(t)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def load_pieces(paths: Sequence[str | Path], validation_fraction: float, measured: str = "auto"):
    """Read logs and split them into estimation and validation pieces (all logs at one sample interval).

    ``measured``: ``auto`` takes ``u_meas, v_meas, r_meas`` in place of ``u, v, r`` where a log has
    them (a simulated log's measurement, what a boat logs), ``yes`` requires them, ``no`` ignores them.
    """
    seen: dict[Path, str] = {}
    for p in paths:  # the same log twice would count its rows twice and shrink the standard errors
        key = Path(os.path.realpath(os.fspath(p)))
        if key in seen:
            raise InputError(f"log {p} is given twice (also as {seen[key]}); give each log once", argument="logs")
        seen[key] = str(p)
    est, val, files, notes = [], [], [], []
    used_meas = False
    have_current = []
    intervals: dict[str, float] = {}
    for path in paths:
        log = read_log(path, required=IDENTIFY_REQUIRED, allow_nan=True)
        df = log.data
        if len(df) > 1:
            steps = np.diff(df["t"].to_numpy(float))
            intervals[str(path)] = h = float(np.median(steps))
            # a few gaps split a log into segments; a jittered clock would split it into nothing
            off = int(np.count_nonzero((steps > 1.5 * h) | (steps < 0.5 * h)))
            if off > max(5, 0.02 * steps.size):
                raise InputError(f"{path}: its time column t is irregular ({off} of {steps.size} steps differ from "
                                 f"the median {h:g} s by more than half); identification needs one sample interval: "
                                 "resample the log onto a uniform grid first", argument="logs")
        cols = [*IDENTIFY_REQUIRED] + [c for c in ("current_u", "current_v") if c in df]
        nan = df[cols].isna().any(axis=1).to_numpy()
        if nan.any():
            notes.append(f"{path}: dropped {int(nan.sum())} row(s) with NaN values")
            df = df[~nan]
        cur_cols = "current_u" in df and "current_v" in df
        have_current.append(cur_cols)
        t = df["t"].to_numpy(float)
        has_meas = all(c in df for c in ("u_meas", "v_meas", "r_meas"))
        if measured == "yes" and not has_meas:
            raise InputError(f"{path}: no measured columns u_meas, v_meas, r_meas; identify with measured='no' "
                             "(its u, v, r are then taken as measured)",
                             cli_message=f"{path}: no measured columns u_meas, v_meas, r_meas; drop --measured "
                                         "(its u, v, r are then taken as measured)")
        use = has_meas and measured != "no"
        used_meas = used_meas or use
        nu = df[["u_meas", "v_meas", "r_meas"] if use else ["u", "v", "r"]].to_numpy(float)
        f = df[["f1", "f2", "f3", "f4"]].to_numpy(float)
        cur = df[["current_u", "current_v"]].to_numpy(float) if cur_cols else None
        files.append({"path": str(path), "rows": int(len(df))})
        n_val = int(round(validation_fraction * len(t)))
        cut = len(t) - n_val
        for part, lo, hi in ((est, 0, cut), (val, cut, len(t))):
            for sl in _split(t[lo:hi]):
                a, b = lo + sl.start, lo + sl.stop
                if b - a >= 15:
                    part.append(Piece(t[a:b], nu[a:b], f[a:b], None if cur is None else cur[a:b]))
    if intervals and max(intervals.values()) > 1.01 * min(intervals.values()):
        shown = ", ".join(f"{Path(k).name} {v:g} s" for k, v in intervals.items())
        raise InputError(f"the logs have different sample intervals ({shown}); identify logs of one rate "
                         "together, or resample them to one interval first")
    if not any(have_current):
        notes.append("no current_u/current_v columns: still water assumed (nu_r = nu)")
    elif not all(have_current):
        notes.append("current columns in some files only: still water assumed for the others")
    if used_meas:
        notes.append("measured velocities (u_meas, v_meas, r_meas) used, as a boat logs them")
    return est, val, files, notes, used_meas



def _smooth_fn(n: int, window: int):
    from scipy.signal import savgol_filter

    w = min(window, n if n % 2 else n - 1)
    order = min(3, w - 1)
    return w, order, (lambda x: savgol_filter(x, w, order, axis=0))


def _shift(pc: Piece, delay: int) -> Piece:
    """The piece with the thrust ``delay`` steps earlier than the velocities it drives."""
    if delay == 0:
        return pc
    return Piece(pc.t[delay:], pc.nu[delay:], pc.f[:-delay], None if pc.cur is None else pc.cur[delay:])


def _forces(f: np.ndarray, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Body force of the forward and of the reverse parts of the thrusts: (n, 3) each."""
    def tau(g):
        return np.column_stack([g[:, 0] + g[:, 1], g[:, 2] + g[:, 3],
                                0.5 * a * (g[:, 0] - g[:, 1]) + 0.5 * b * (g[:, 2] - g[:, 3])])
    return tau(np.clip(f, 0, None)), tau(np.clip(f, None, 0))


def _sample_forces(f: np.ndarray, p: VesselParams, lag: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The forward and reverse body forces at the samples of one piece's thrusts ``f``: with a ``lag`` [s] what
    the lag delivers then (it is linear: the two parts pass it separately), else the mean of the steps on either
    side (thrust is held over ``[t_k, t_k+1)``)."""
    if lag > 1e-6:
        return tuple(_lagged(part, np.array([0, len(f)]), lag, h)[0] for part in _forces(f, p.a, p.b))
    g = f.copy()
    g[1:] = 0.5 * (f[1:] + f[:-1])
    return _forces(g, p.a, p.b)


@dataclass
class _Design:
    """Stage-1 rows of all pieces: per channel, regressors (n, P) and target (n,), and the segment of each row."""

    A: list[np.ndarray]
    y: list[np.ndarray]
    seg: list[np.ndarray]
    names: list[str]


def _design(pieces: list[Piece], p: VesselParams, window: int, seg_len: int, quadratic: bool,
            reverse: bool, lag: float = 0.0) -> _Design:
    """Filtered equation-error rows for the unknowns in ``names`` order (theta, dq, e).

    With a thrust ``lag`` [s] the force at a sample is the thrust the lag delivers then (continuous),
    not the commands': a stage 1 blind to a 0.5 s lag can give non-positive drags.
    """
    from scipy.signal import savgol_filter

    names = list(THETA_NAMES) + (list(QUAD_NAMES) if quadratic else []) + (["reverse_efficiency"] if reverse else [])
    A = [[], [], []]
    Y = [[], [], []]
    S = [[], [], []]
    seg0 = 0
    for pc in pieces:
        n = len(pc.t)
        w, order, sm = _smooth_fn(n, window)
        h = float(np.median(np.diff(pc.t)))
        acc = savgol_filter(pc.nu, w, order, deriv=1, delta=h, axis=0)
        u, v, r = pc.nu.T
        cu, cv = (pc.cur.T if pc.cur is not None else (0.0, 0.0))
        ur, vr = u - cu, v - cv
        pos, neg = _sample_forces(pc.f, p, lag, h)
        z = np.zeros(n)
        # X: m11 u' - m22 v r + d11 ur + dq11 |ur| ur - e X- = X+ ;  Y and N alike (C(nu) as in model.body_rhs)
        cols = [[acc[:, 0], -sm(v * r), z, sm(ur), z, z], [sm(u * r), acc[:, 1], z, z, sm(vr), z],
                [-sm(u * vr), sm(v * ur), acc[:, 2], z, z, sm(r)]]
        if quadratic:
            q = [sm(np.abs(ur) * ur), sm(np.abs(vr) * vr), sm(np.abs(r) * r)]
            for i in range(3):
                cols[i] += [q[i] if j == i else z for j in range(3)]
        if reverse:
            for i in range(3):
                cols[i].append(-sm(neg[:, i]))
        k = w // 2
        keep = slice(k, n - k) if n > 2 * k + 2 else slice(0, n)
        idx = np.arange(n)[keep]
        seg = seg0 + idx // seg_len
        seg0 = int(seg.max()) + 1 if idx.size else seg0
        for i in range(3):
            A[i].append(np.column_stack(cols[i])[keep])
            Y[i].append(sm(pos[:, i])[keep] if reverse else sm(pos[:, i] + neg[:, i])[keep])
            S[i].append(seg)
    return _Design([np.concatenate(a) for a in A], [np.concatenate(y) for y in Y],
                   [np.concatenate(s) for s in S], names)


def _input_delay(pieces: list[Piece], p: VesselParams, window: int, max_delay: int) -> int:
    """The input delay [steps] at which the body force best correlates with the acceleration it causes.

    ``M nu_dot = B f - ...``: the acceleration answers the thrust at once, so the lag of the largest
    cross-correlation between the (smoothed) thrust force and the differentiated velocity is the
    delay between a logged thrust and its effect (actuation plus measurement delay, plus most of a
    thrust lag). Robust to measurement noise, unlike the equation-error residual.
    """
    from scipy.signal import savgol_filter

    score = np.zeros(max_delay + 1)
    for pc in pieces:
        n = len(pc.t)
        if n < 4 * (max_delay + 1) + 15:
            continue
        w, order, sm = _smooth_fn(n, window)
        acc = savgol_filter(pc.nu, w, order, deriv=1, delta=float(np.median(np.diff(pc.t))), axis=0)
        pos, neg = _forces(pc.f, p.a, p.b)
        tau = sm(pos + neg)
        for d in range(max_delay + 1):
            for i in range(3):
                a, t_ = acc[d:, i], tau[:n - d, i]
                if a.std() > 0 and t_.std() > 0:
                    score[d] += len(a) * float(np.corrcoef(a, t_)[0, 1])
    return int(np.argmax(score))


@dataclass
class Candidate:
    """One actuator structure tried by :func:`_structures`: its delay, lag and held-out simulation error."""

    delay: int
    lag: bool
    lag_s: float  # the lag the subset fit found [s] (0 without lag)
    heldout: float  # held-out multi-step simulation error: mean squared residual, scaled by each channel's std
    x: np.ndarray | None = None  # the subset fit's estimates (names of the design, then thrust_lag)


def _structures(est, val, p: VesselParams, window: int, seg_len: int, quadratic: bool, reverse: bool,
                pairs, d0: int, n_segments: int = 16) -> list[Candidate]:
    """Fit each ``(delay, lag)`` structure of ``pairs`` on the first ``n_segments`` segments; score it on the
    held-out pieces.

    The score is the **multi-step simulation error** on data the fit never saw: each held-out segment
    simulated over its whole length (10 s) with the fitted parameters frozen; only what no model
    knows in advance is fitted per segment, its initial velocity and its constant bias force (the
    wind's slow part), as a controller's estimator would. Without them the held-out error is the
    disturbance's drift, the same for every structure (measured: within 1 % of each other under
    ``paper``). A thrust lag smears the thrust-to-acceleration correlation and trades against a longer
    pure delay; only the simulation tells them apart.
    """
    out = []
    top = max(d for d, _ in pairs)
    for d in sorted({d for d, _ in pairs}):
        pcs = [_shift(pc, d) for pc in est if len(pc.t) - d >= 15]
        held = [_aligned(pc, d, top) for pc in (val or est) if len(pc.t) - top >= 15]
        design = _design(pcs, p, window, seg_len, quadratic=quadratic, reverse=reverse)
        x0 = _equation_error(design, False)[0]
        segs = _segments(pcs, seg_len, window, p.a, p.b)
        if not np.all(x0[:6] > 0) or segs is None:
            continue
        x0 = _nonnegative_drag(x0, design.names)
        scored = _segments(held, seg_len, window, p.a, p.b)
        for lag in sorted({lag for dd, lag in pairs if dd == d}):
            names = design.names + (["thrust_lag"] if lag else [])
            # the lag's first guess: the steps the correlation peak lies beyond this delay (half a step at least)
            start = np.concatenate([x0, [max(0.5, d0 - d) * float(np.median(np.diff(pcs[0].t)))]]) if lag else x0
            x, *_ = _simulation_error(start, names, _first_segments(segs, n_segments), p, bias=False)
            score = math.nan if scored is None else _simulation_error(x, names, scored, p, bias=True, fixed=True)[2]
            out.append(Candidate(d, lag, _vessel(p, x, names, d).thrust_lag, score, x))
    return out


def _aligned(pc: Piece, delay: int, top: int) -> Piece:
    """``pc`` shifted by ``delay`` steps, its velocities cut as for the longest delay ``top``: every candidate
    delay is then scored on the same velocity samples."""
    n = len(pc.t)
    return Piece(pc.t[top:], pc.nu[top:], pc.f[top - delay:n - delay], None if pc.cur is None else pc.cur[top:])


def _vessel(p: VesselParams, x: np.ndarray, names: list[str], delay: int, dead_band: float = 0.0) -> VesselParams:
    """The vessel of estimates ``x`` (in ``names`` order) on the known ``p`` (a, b, f_max), with its actuator."""
    vals = dict(zip(names, x))
    extra = {n: float(vals[n]) for n in QUAD_NAMES if n in vals}
    if "reverse_efficiency" in vals:
        extra["reverse_efficiency"] = float(min(max(vals["reverse_efficiency"], 0.05), 1.0))
    if "thrust_lag" in vals:
        extra["thrust_lag"] = float(min(max(vals["thrust_lag"], 0.0), MAX_LAG))
    return replace(p.with_theta(np.asarray(x[:6])), actuation_delay=delay, dead_band=float(dead_band), **extra)


def _nonnegative_drag(x: np.ndarray, names: list[str]) -> np.ndarray:
    """Stage-1 estimates with negative quadratic drags set to zero (a plant has none)."""
    return np.array([max(v, 0.0) if n in QUAD_NAMES else v for n, v in zip(names, x)])


#: the axis along which each entry of :func:`_segments`' output runs over segments
SEGMENT_AXIS = {"nu0": 0, "bias": 0, "tau_pos": 2, "tau_neg": 2, "cur": 2, "meas": 1, "h": 1, "index": 1,
                "cmd_pos": None, "cmd_neg": None, "starts": None}


def _first_segments(segs: dict, keep: int) -> dict:
    """The first ``keep`` segments of :func:`_segments`' output."""
    rows = np.arange(min(keep, segs["nu0"].shape[0]))
    return {k: v if v is None or SEGMENT_AXIS[k] is None else np.take(v, rows, axis=SEGMENT_AXIS[k])
            for k, v in segs.items()}


def _demean(x: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """``x`` minus its mean within each segment (projects out one constant per segment)."""
    count = np.bincount(seg)
    count = np.where(count > 0, count, 1)
    if x.ndim == 1:
        return x - (np.bincount(seg, x) / count)[seg]
    means = np.stack([np.bincount(seg, x[:, j]) for j in range(x.shape[1])], axis=1) / count[:, None]
    return x - means[seg]


def _equation_error(d: _Design, bias: bool):
    """Stage 1: weighted least squares over the three channels; returns (x, se, cond, residual RMS, scale)."""
    wts = [1.0 / max(np.sqrt(np.mean(yi ** 2)), 1e-12) for yi in d.y]
    A = [(_demean(a, s) if bias else a) * w for a, s, w in zip(d.A, d.seg, wts)]
    y = [(_demean(yi, s) if bias else yi) * w for yi, s, w in zip(d.y, d.seg, wts)]
    Aw, yw = np.concatenate(A), np.concatenate(y)
    scale = np.linalg.norm(Aw, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    As = Aw / scale
    sv = np.linalg.svd(As[:, :6], compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 1e-300 else math.inf
    coef = np.linalg.lstsq(As, yw, rcond=None)[0]
    res = yw - As @ coef
    clusters = np.concatenate(d.seg)
    se = _cluster_se(As, res, clusters) / scale
    return coef / scale, se, cond, float(np.sqrt(np.mean(res ** 2))), As


def _cluster_se(J: np.ndarray, res: np.ndarray, clusters: np.ndarray) -> np.ndarray:
    """Cluster-robust (sandwich) standard errors of a least-squares fit with Jacobian ``J`` and residuals ``res``."""
    bread = np.linalg.pinv(J.T @ J)
    g = J * res[:, None]
    meat_rows = np.zeros((int(clusters.max()) + 1, J.shape[1]))
    np.add.at(meat_rows, clusters, g)
    G = len(np.unique(clusters))
    meat = meat_rows.T @ meat_rows * (G / max(G - 1, 1))  # small-sample factor
    cov = bread @ meat @ bread
    return np.sqrt(np.clip(np.diag(cov), 0, None))


def _segment_se(theta: np.ndarray, own: np.ndarray, r: np.ndarray, jackknife: bool = False) -> np.ndarray:
    """:func:`_cluster_se` of the shared unknowns of a simulation-error fit, segment by segment.

    ``theta (S, n, P)``: each segment's rows of the Jacobian in the ``P`` shared unknowns; ``own (S, n, q)``:
    in that segment's own unknowns (initial velocities, biases), which no other segment's rows touch;
    ``r (S, n)``: the residuals. With clusters = segments, the shared unknowns' block of the sandwich
    ``A^-1 M A^-1`` (A = J'J) is exactly the sandwich of the *profiled* Jacobian: each segment's shared
    columns minus their projection on its own columns (the Schur complement of the block-diagonal part),
    so it costs S small solves, not a pseudo-inverse of the whole normal matrix (tested against
    :func:`_cluster_se` of the full Jacobian).

    ``jackknife``: the delete-one-segment jackknife instead (Efron's, with each fit without segment ``g`` one
    Gauss-Newton step from the whole fit, ``delta_g = (A - A_g)^-1 s_g``: exact for a linear least-squares
    problem, tested against refits), ``(S - 1) / S sum_g (delta_g - mean)(delta_g - mean)'``. With few
    segments for the unknowns (24 segments of a 300 s log for 11 unknowns) the sandwich is too small — each
    segment's own residuals are pulled towards the fit by its leverage — and the jackknife undoes that
    (its variance is the sandwich with each segment's score divided by ``1 - leverage``, about).
    """
    S = theta.shape[0]
    gram = np.einsum("sri,srj->sij", own, own)
    tilde = theta - own @ (np.linalg.pinv(gram) @ np.einsum("sri,srj->sij", own, theta))
    per = np.einsum("sri,srj->sij", tilde, tilde)
    A = per.sum(0)
    g = np.einsum("srp,sr->sp", tilde, r)
    if jackknife and S > 1:
        delta = np.einsum("sij,sj->si", np.linalg.pinv(A[None] - per), g)
        dev = delta - delta.mean(0)
        return np.sqrt(np.clip(np.diag(dev.T @ dev) * (S - 1) / S, 0, None))
    bread = np.linalg.pinv(A)
    meat = g.T @ g * (S / max(S - 1, 1))  # small-sample factor, as _cluster_se
    return np.sqrt(np.clip(np.diag(bread @ meat @ bread), 0, None))


def _block_lm(resid, blocks, x: np.ndarray, lower: np.ndarray, upper: np.ndarray, P: int, S: int, q: int,
              ftol: float = 1e-7, max_iter: int = 100):
    """Levenberg–Marquardt for a simulation-error fit: ``P`` shared unknowns, then ``q`` per segment.

    The unknowns are ``[shared (P), initial velocities (S x 3), biases (S x (q - 3))]``; ``blocks(x)`` gives
    each segment's residuals' Jacobian in the shared unknowns ``(S, n, P)`` and in its own ``(S, n, q)``.
    The normal equations are block-arrow shaped (each segment's own unknowns touch only its rows), so each
    step is solved *exactly* through the Schur complement: S small q x q solves and one P x P solve,
    instead of an iterative sparse solver (whose inexact steps crawl on this ill-conditioned problem: TRF
    with lsmr took 52 iterations for an hour of field log where these take 24, 8 for a 16-segment fit). Marquardt's scaling (the diagonal of J'J), Nielsen's damping
    update; the shared unknowns are kept within ``[lower, upper]`` (one on its bound that the gradient pushes
    out is held there for the step, the others projected). Stops when a step lowers the cost by less than
    ``ftol`` of it (1e-7: the tail converges linearly, about 0.6 a step on an hour of field log, so the cost is
    then within about 2e-7 of its minimum; scipy's 1e-8 takes 4 steps more for 1e-6 relative in the estimates). A projection method: a bound that an early step
    overshoots holds its unknown there, so it suits bounds the data do not cross on the way (the physical
    ones here: positive masses and drags, a lag of at least 0, a reverse efficiency of at most 1).
    Returns ``x``, its residuals and the Jacobian blocks at ``x``.
    """
    def own_index():
        idx = np.empty((S, q), dtype=int)
        idx[:, :3] = P + np.arange(S)[:, None] * 3 + np.arange(3)
        if q > 3:
            idx[:, 3:] = P + 3 * S + np.arange(S)[:, None] * (q - 3) + np.arange(q - 3)
        return idx

    own_at = own_index()
    x = x.copy()
    x[:P] = np.clip(x[:P], lower, upper)
    r = resid(x)
    cost = 0.5 * float(r @ r)
    lam, nu = 1e-2, 2.0
    jt = je = None
    for _ in range(max_iter):
        jt, je = blocks(x)
        rs = _per_segment(r, S)
        flat = jt.reshape(-1, P) if P else np.zeros((jt.shape[0] * jt.shape[1], 0))
        jt_t, je_t = jt.transpose(0, 2, 1), je.transpose(0, 2, 1)  # batched BLAS products, not einsum loops
        a_tt, g_t = flat.T @ flat, flat.T @ rs.ravel()
        a_te, a_ee = jt_t @ je, je_t @ je
        g_e = (je_t @ rs[:, :, None])[:, :, 0]
        d_t = np.maximum(np.diag(a_tt), 1e-12 * max(np.diag(a_tt).max(initial=0.0), 1e-300))
        d_e = np.maximum(np.einsum("sii->si", a_ee), 1e-12 * max(np.einsum("sii->si", a_ee).max(initial=0.0), 1e-300))
        # a shared unknown on its bound that the gradient pushes outward stays there this step (an active set:
        # a projected step would drag the others along a direction it cannot take, and crawl)
        held = ((x[:P] <= lower) & (g_t > 0)) | ((x[:P] >= upper) & (g_t < 0))
        free = ~held
        accepted = False
        while not accepted and lam < 1e16:
            inv = np.linalg.inv(a_ee + lam * d_e[:, :, None] * np.eye(q))
            w = a_te @ inv  # (S, P, q)
            schur = a_tt + lam * np.diag(d_t) - np.einsum("spq,srq->pr", w, a_te)
            rhs = -(g_t - np.einsum("spq,sq->p", w, g_e))
            d_theta = np.zeros(P)
            if free.any():
                d_theta[free] = np.linalg.solve(schur[np.ix_(free, free)], rhs[free])
            d_own = np.einsum("sij,sj->si", inv, -g_e - np.einsum("spq,p->sq", a_te, d_theta))
            step = np.zeros_like(x)
            step[:P] = d_theta
            step[own_at] = d_own
            trial = x + step
            trial[:P] = np.clip(trial[:P], lower, upper)
            r_new = resid(trial)
            cost_new = 0.5 * float(r_new @ r_new) if np.all(np.isfinite(r_new)) else math.inf
            if cost_new < cost:
                accepted = True
                gain = cost - cost_new
                # predicted reduction of the damped step (Nielsen): rho near 1 means the model holds, less damping
                real = trial - x
                predicted = -(g_t @ real[:P] + np.einsum("sq,sq->", g_e, real[own_at])) - 0.5 * (
                    real[:P] @ a_tt @ real[:P] + 2 * np.einsum("p,spq,sq->", real[:P], a_te, real[own_at])
                    + np.einsum("si,sij,sj->", real[own_at], a_ee, real[own_at]))
                rho = gain / predicted if predicted > 0 else 0.0
                lam *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
                nu = 2.0
                x, r = trial, r_new
                done = gain <= ftol * cost
                cost = cost_new
                if done:
                    return x, r, blocks(x)
            else:
                lam *= nu
                nu *= 2.0
        if not accepted:  # no step lowers the cost: a minimum to the solver's precision (jt, je are at x)
            return x, r, (jt, je)
    return x, r, blocks(x)  # the iteration budget ran out after a step: the blocks at the last x


def _per_segment(a: np.ndarray, S: int) -> np.ndarray:
    """Residual-ordered values (sample k, segment s, channel c) regrouped per segment: ``(S, 3 L)``."""
    return a.reshape(-1, S, 3).transpose(1, 0, 2).reshape(S, -1)


def _simulate(x: np.ndarray, segs: dict[str, np.ndarray], p: VesselParams, names: list[str],
              residual=None) -> np.ndarray:
    """Simulate all segments at once: velocities (L, S, 3) for L steps of S segments (see :func:`_simulate_many`)."""
    return _simulate_many(np.asarray(x, dtype=float)[None, :], segs["nu0"][None], segs["bias"][None], segs, names,
                          residual)[:, 0]


_RK4 = []  # the compiled simulate_many, loaded on first use ([None] without a C compiler)


def _rk4_kernel():
    if not _RK4:
        from .compiled import c_library

        so = c_library("identify-rk4", Path(__file__).with_name("identify_rk4.c"))
        if so is not None:
            dp, i = ctypes.POINTER(ctypes.c_double), ctypes.c_int
            # L, G, S, par, y0, bias, forces, which, h, cur, quadratic, out
            so.simulate_many.argtypes = [i, i, i] + [dp] * 4 + [ctypes.POINTER(i), dp, dp, i, dp]
            so.simulate_many.restype = None
        _RK4.append(so)
    return _RK4[0]


def _stage_forces(e_all: np.ndarray, lag_all: np.ndarray, segs: dict[str, np.ndarray], h: float):
    """The thrusts' body forces at the RK4 stage times (start, middle, end of each step), ``(K, 3, L, 3, S)``
    for the K distinct (reverse efficiency, lag) pairs of the parameter sets, and each set's pair ``(G,)``:
    the forces depend on those two only, so they are computed once per pair."""
    keys: dict[tuple[float, float], int] = {}
    which = np.empty(len(e_all), dtype=np.intc)
    forces = []
    for g, key in enumerate(zip(e_all.tolist(), lag_all.tolist())):
        if key not in keys:
            keys[key] = len(forces)
            e, lag = key
            tau = segs["tau_pos"] + e * segs["tau_neg"]  # (L, 3, S)
            if lag > 1e-6:
                a, half = _lagged(segs["cmd_pos"] + e * segs["cmd_neg"], segs["starts"], lag, h)
                a = a[segs["index"]].transpose(0, 2, 1)
                forces.append((a, tau + (a - tau) * half, tau + (a - tau) * half * half))
            else:
                forces.append((tau, tau, tau))
        which[g] = keys[key]
    return np.array(forces), which


def _simulate_many(X: np.ndarray, NU0: np.ndarray, BIAS: np.ndarray, segs: dict[str, np.ndarray],
                   names: list[str], residual=None) -> np.ndarray:
    """Simulate G parameter sets at once: ``X (G, P)``, initial velocities and biases ``(G, S, 3)``.

    Returns velocities ``(L, G, S, 3)``. One batched RK4 run for every set: a finite-difference
    Jacobian (:func:`_simulation_error`) costs about one simulation instead of one per column, because
    NumPy's cost here is per operation, not per element. With ``thrust_lag`` among ``names`` the
    delivered force follows the commands through the lag as in the simulator: ``f(t) = c + (a - c)
    e^(-t/lag)`` over a step, sampled at the RK4 stage times. ``residual`` (:class:`asvctl.residual.ResidualModel`)
    adds its learned force to every copy's.
    """
    G, S = NU0.shape[:2]
    col = {n: i for i, n in enumerate(names)}
    quadratic = any(n in col for n in QUAD_NAMES)
    e_all = X[:, col["reverse_efficiency"]] if "reverse_efficiency" in col else np.ones(G)
    lag_all = X[:, col["thrust_lag"]] if "thrust_lag" in col else np.zeros(G)
    h = segs["h"]  # (L, S)
    L = h.shape[0]
    hh = float(np.median(h))
    bias = BIAS.transpose(0, 2, 1)  # (G, 3, S)
    forces, which = _stage_forces(e_all, lag_all, segs, hh)
    per_set = np.column_stack([X[:, col[n]] if n in col else np.zeros(G) for n in (*THETA_NAMES, *QUAD_NAMES)])
    so = _rk4_kernel() if residual is None else None
    if so is not None:  # the same RK4 in C, the sets' forces shared (no G-fold copies, no NumPy temporaries)
        out = np.empty((L, 3, G * S))
        dp = ctypes.POINTER(ctypes.c_double)
        ptr = lambda a: a.ctypes.data_as(dp)  # noqa: E731  (each array lives until the call returns)
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (per_set, NU0, bias, forces, h)]
        cur = None if segs["cur"] is None else np.ascontiguousarray(segs["cur"], dtype=float)
        so.simulate_many(L, G, S, *map(ptr, arrays[:4]), which.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
                         ptr(arrays[4]), None if cur is None else ptr(cur), int(quadratic), ptr(out))
        return out.reshape(L, 3, G, S).transpose(0, 2, 3, 1)
    stages = [np.empty((L, 3, G, S)) for _ in range(3)]
    for g in range(G):
        for i, st in enumerate(stages):
            st[:, :, g] = forces[which[g], i] + bias[g]
    stages = [st.reshape(L, 3, G * S) for st in stages]

    def par(i):  # (G * S,) per vessel copy
        return np.repeat(per_set[:, i], S)

    m11, m22, m33, d11, d22, d33 = (par(i) for i in range(6))
    dq = [par(i) for i in range(6, 9)]
    cur = segs["cur"]
    hs = np.tile(h, (1, G))  # (L, G * S)
    cu_all = None if cur is None else np.tile(cur, (1, 1, G))  # (L, 2, G * S)

    def acc(u, v, r, X_, Y_, N_, cu, cv):
        ur, vr = u - cu, v - cv
        dx, dy, dn = d11 * ur, d22 * vr, d33 * r
        if quadratic:
            dx, dy, dn = dx + dq[0] * np.abs(ur) * ur, dy + dq[1] * np.abs(vr) * vr, dn + dq[2] * np.abs(r) * r
        if residual is not None:
            gx, gy, gn = residual.force(ur, vr, r)
            dx, dy, dn = dx - gx, dy - gy, dn - gn
        return ((X_ + m22 * v * r - dx) / m11, (Y_ - m11 * u * r - dy) / m22,
                (N_ - (m22 * v * ur - m11 * u * vr) - dn) / m33)

    y = NU0.reshape(G * S, 3).T.copy()
    u, v, r = y[0], y[1], y[2]
    out = np.empty((L, 3, G * S))
    zero = np.zeros(G * S)
    for k in range(L):
        out[k, 0], out[k, 1], out[k, 2] = u, v, r
        cu, cv = (zero, zero) if cu_all is None else (cu_all[k, 0], cu_all[k, 1])
        t0, tm, te, hk = stages[0][k], stages[1][k], stages[2][k], hs[k]
        k1 = acc(u, v, r, t0[0], t0[1], t0[2], cu, cv)
        h2 = 0.5 * hk
        k2 = acc(u + h2 * k1[0], v + h2 * k1[1], r + h2 * k1[2], tm[0], tm[1], tm[2], cu, cv)
        k3 = acc(u + h2 * k2[0], v + h2 * k2[1], r + h2 * k2[2], tm[0], tm[1], tm[2], cu, cv)
        k4 = acc(u + hk * k3[0], v + hk * k3[1], r + hk * k3[2], te[0], te[1], te[2], cu, cv)
        h6 = hk / 6.0
        u = u + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        v = v + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        r = r + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
    return out.reshape(L, 3, G, S).transpose(0, 2, 3, 1)


def _segments(pieces: list[Piece], length: int, window: int, a: float, b: float,
              dead_band: float = 0.0) -> dict[str, np.ndarray] | None:
    """Cut pieces into equal segments of ``length`` steps for the batched simulation.

    Besides the segments' held body forces (``tau_pos``/``tau_neg``: the forward and reverse parts of
    the commands, after a ``dead_band``), it keeps each piece's whole command sequence (``cmd_pos``,
    ``cmd_neg``, concatenated, with ``starts`` where each piece begins) and where each segment's steps
    lie in it (``index``), so that a thrust lag can filter the commands over the whole piece: the
    delivered thrust at a segment's start is then what the commands before it left, not a guess.
    """
    nu0, idx, cur, meas, h = [], [], [], [], []
    cmd_pos, cmd_neg, starts = [], [], []
    any_cur = any(pc.cur is not None for pc in pieces)
    offset = 0
    for pc in pieces:
        n = len(pc.t)
        _, _, sm = _smooth_fn(n, window)
        smooth = sm(pc.nu)
        dt = np.diff(pc.t)
        f = np.where(np.abs(pc.f) < dead_band, 0.0, pc.f) if dead_band > 0 else pc.f
        pos, neg = _forces(f, a, b)
        cmd_pos.append(pos)
        cmd_neg.append(neg)
        starts.append(offset)
        # the body-frame current turns with the vessel within a step: use the step's mean
        cur_mid = None if pc.cur is None else np.concatenate([0.5 * (pc.cur[1:] + pc.cur[:-1]), pc.cur[-1:]])
        for s in range(0, n - length, length):
            sl = slice(s, s + length)
            nu0.append(smooth[s])
            idx.append(offset + np.arange(s, s + length))
            cur.append(cur_mid[sl] if cur_mid is not None else np.zeros((length, 2)))
            meas.append(pc.nu[sl])
            h.append(dt[sl])
        offset += n
    if not nu0:
        return None
    index = np.stack(idx, axis=1)  # (L, S)
    cp, cn = np.concatenate(cmd_pos), np.concatenate(cmd_neg)
    return {"nu0": np.array(nu0), "tau_pos": cp[index].transpose(0, 2, 1), "tau_neg": cn[index].transpose(0, 2, 1),
            "bias": np.zeros((index.shape[1], 3)),
            "cur": np.stack(cur, axis=0).transpose(1, 2, 0) if any_cur else None,
            "meas": np.stack(meas, axis=0).transpose(1, 0, 2), "h": np.stack(h, axis=1),
            "index": index, "cmd_pos": cp, "cmd_neg": cn, "starts": np.array(starts + [offset])}


def _lagged(cmd: np.ndarray, starts: np.ndarray, lag: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The delivered thrust of a first-order lag ``lag`` [s] at each step's start and the factor e^(-h/2lag).

    ``a[k+1] = c[k] + (a[k] - c[k]) e^(-h/lag)`` within each piece (``starts``), from ``a = c`` at its
    first step (the thrusters settled on the first command): the simulator's own discretisation.
    """
    from scipy.signal import lfilter

    alpha = math.exp(-h / lag)
    out = np.empty_like(cmd)
    for lo, hi in zip(starts[:-1], starts[1:]):
        if hi == lo:
            continue
        c = cmd[lo:hi]
        y = lfilter([1.0 - alpha], [1.0, -alpha], c, axis=0, zi=(alpha * c[0])[None, :])[0]
        out[lo] = c[0]
        out[lo + 1:hi] = y[:-1]
    return out, math.exp(-0.5 * h / lag)


def _simulation_error(x0: np.ndarray, names: list[str], segs: dict[str, np.ndarray], base: VesselParams, bias: bool,
                      fixed: bool = False, residual=None):
    """Stage 2: fit the unknowns, every segment's initial velocity (and bias force) to the logged velocities.

    Returns the estimates, their standard errors and the mean squared (scaled) residual. ``fixed``:
    the unknowns stay at ``x0``; only the segments' initial velocities (and biases) are fitted (the
    held-out score of :func:`_structures`).

    Estimating the initial states (true multiple shooting) and the biases keeps the residuals close
    to white; the standard errors are cluster-robust over segments all the same.
    """
    meas = segs["meas"]
    L, S, _ = meas.shape
    P = 0 if fixed else len(names)
    nb = 3 if bias else 0
    theta = np.asarray(x0, dtype=float)
    sd = meas.reshape(-1, 3).std(0)
    sd = np.where(sd > 0, sd, 1.0)

    def unpack(x):
        segs["nu0"] = x[P:P + 3 * S].reshape(S, 3)
        segs["bias"] = x[P + 3 * S:].reshape(S, 3) if bias else np.zeros((S, 3))

    def resid(x):
        unpack(x)
        return ((_simulate(theta if fixed else x[:P], segs, base, names, residual) - meas) / sd).ravel()

    q = 3 + nb
    groups = P + q  # each unknown, then the initial velocity (and bias) of one channel in every segment

    def blocks(x):
        """Forward differences, every column group in one batched simulation (:func:`_simulate_many`): the
        Jacobian per segment in the shared unknowns ``(S, 3 L, P)`` and in the segment's own ``(S, 3 L, q)``."""
        th = theta if fixed else x[:P]
        nu0 = x[P:P + 3 * S].reshape(S, 3)
        b0 = x[P + 3 * S:].reshape(S, 3) if bias else np.zeros((S, 3))
        X = np.repeat(th[None, :], 1 + groups, axis=0)
        NU0 = np.repeat(nu0[None], 1 + groups, axis=0)
        B0 = np.repeat(b0[None], 1 + groups, axis=0)
        step_p = FD_STEP * np.maximum(1.0, np.abs(x[:P]))
        X[1 + np.arange(P), np.arange(P)] += step_p
        step_nu = FD_STEP * np.maximum(1.0, np.abs(nu0))  # (S, 3)
        step_b = FD_STEP * np.maximum(1.0, np.abs(b0))
        for ch in range(3):
            NU0[1 + P + ch, :, ch] += step_nu[:, ch]
            if bias:
                B0[1 + P + 3 + ch, :, ch] += step_b[:, ch]
        sim = (_simulate_many(X, NU0, B0, segs, names, residual) - meas[:, None]) / sd  # (L, 1 + groups, S, 3)
        dif = sim[:, 1:] - sim[:, :1]  # (L, group, S, c)
        jt = (dif[:, :P] / step_p[None, :, None, None]).transpose(2, 0, 3, 1).reshape(S, 3 * L, P)
        parts = [dif[:, P:P + 3] / step_nu.T[None, :, :, None]]
        if bias:
            parts.append(dif[:, P + 3:] / step_b.T[None, :, :, None])
        je = np.concatenate(parts, axis=1).transpose(2, 0, 3, 1).reshape(S, 3 * L, q)
        return jt, je

    x_init = np.concatenate([x0[:P], segs["nu0"].ravel(), np.zeros(nb * S)])
    low = {"reverse_efficiency": 0.05, "thrust_lag": 0.0}
    high = {"reverse_efficiency": 1.0, "thrust_lag": MAX_LAG}
    lower = np.array([low.get(n, 1e-9 * abs(v)) for n, v in zip(names[:P], x0)])
    upper = np.array([high.get(n, np.inf) for n in names[:P]])
    x_init[:P] = np.clip(x_init[:P], lower + 1e-9, upper)
    x, r, (jt, je) = _block_lm(resid, blocks, x_init, lower, upper, P, S, q)
    unpack(x)
    se = _segment_se(jt, je, _per_segment(r, S), jackknife=JACKKNIFE) if P else np.zeros(0)
    return x[:P], se, float(np.mean(r ** 2))


def _noise_std(pieces: list[Piece]) -> np.ndarray:
    """Per-channel std of the measurement noise, from what a short smoother removes from u, v, r.

    White noise of std s leaves ``s^2 * (1 - 2 c0 + sum c^2)`` in ``x - smooth(x)`` (c the smoother's
    coefficients); the vessel's own motion is slow at 10 Hz and passes the smoother almost untouched.
    """
    from scipy.signal import savgol_coeffs, savgol_filter

    c = savgol_coeffs(7, 2)
    gain = 1.0 - 2.0 * c[len(c) // 2] + float(np.sum(c ** 2))
    resid = [pc.nu - savgol_filter(pc.nu, 7, 2, axis=0) for pc in pieces if len(pc.t) >= 7]
    if not resid:
        return np.zeros(3)
    return np.sqrt(np.concatenate(resid).var(0) / gain)


def _all_unknowns(params: VesselParams) -> tuple[list[str], np.ndarray]:
    """Every fitted parameter of ``params`` with its name, as :func:`_simulate` takes them."""
    names = list(THETA_NAMES) + list(QUAD_NAMES) + ["reverse_efficiency", "thrust_lag"]
    return names, np.array([*params.theta, params.dq11, params.dq22, params.dq33, params.reverse_efficiency,
                            params.thrust_lag])


def _validate(params: VesselParams, pieces: list[Piece], seg_len: int, window: int) -> dict[str, float]:
    """Held-out NRMSE of the identified vessel, simulated from each segment's start (no bias, no fitting)."""
    segs = _segments(pieces, seg_len, window, params.a, params.b, params.dead_band)
    if segs is None:
        segs = _segments(pieces, min(len(pc.t) for pc in pieces) - 1, window, params.a, params.b, params.dead_band)
    names, x = _all_unknowns(params)
    sim = _simulate(x, segs, params, names, params.residual)
    err = (sim - segs["meas"]).reshape(-1, 3)
    sd = segs["meas"].reshape(-1, 3).std(0)
    return {c: float(np.sqrt(np.mean(err[:, i] ** 2)) / sd[i]) if sd[i] > 0 else math.nan
            for i, c in enumerate(CHANNELS)}


RESIDUALS = ("none", "mlp")
RESIDUAL_GAIN = 0.02  # a residual model is kept when it lowers the held-out multi-step error by 2 %
RESIDUAL_FLOOR = 1e-3  # below this held-out error (a share of the logs' variance) there is nothing left to learn
RESIDUAL_RANGE = 3.0  # unstable: a held-out simulation leaves 3x the largest logged |velocity| (or overflows)


def _residual_data(pieces: list[Piece], p: VesselParams, window: int, seg_len: int):
    """The grey-box model's residual forces in the logs: ``(z, target, segment)`` with ``z (n, 3)`` the
    (smoothed) relative velocities, ``target (n, 3)`` ``M nu_dot`` minus the model's forces (thrust
    through the identified actuator, Coriolis, drag), ``segment (n,)`` the 10 s segment of each sample."""
    from scipy.signal import savgol_filter

    from .model import body_rhs

    lin = replace(p, residual=None)
    Z, T, S = [], [], []
    seg0 = 0
    for pc in pieces:
        n = len(pc.t)
        w, order, sm = _smooth_fn(n, window)
        k = w // 2
        if n <= 2 * k + 2:
            continue
        h = float(np.median(np.diff(pc.t)))
        acc = savgol_filter(pc.nu, w, order, deriv=1, delta=h, axis=0)
        nu = sm(pc.nu)
        f = np.where(np.abs(pc.f) < p.dead_band, 0.0, pc.f) if p.dead_band > 0 else pc.f
        pos, neg = _sample_forces(f, p, p.thrust_lag, h)
        tau = sm(pos + p.reverse_efficiency * neg)
        cur = None if pc.cur is None else sm(pc.cur).T
        model_acc = np.stack(body_rhs(nu.T, tau.T, cur, lin, np), axis=1)
        target = (acc - model_acc) * np.array([p.m11, p.m22, p.m33])
        z = nu.copy()
        if pc.cur is not None:
            z[:, :2] -= sm(pc.cur)
        keep = slice(k, n - k)
        idx = np.arange(n)[keep]
        Z.append(z[keep])
        T.append(target[keep])
        S.append(seg0 + idx // seg_len)
        seg0 = int(S[-1].max()) + 1
    if not Z:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=int)
    return np.concatenate(Z), np.concatenate(T), np.concatenate(S)


def _heldout_score(params: VesselParams, pieces: list[Piece], seg_len: int, window: int, residual=None) -> float:
    """The structure search's held-out multi-step simulation error (:func:`_structures`) of ``params``, with
    ``residual`` added: parameters frozen, each segment's initial velocity and bias force refitted."""
    segs = _segments(pieces, seg_len, window, params.a, params.b, params.dead_band)
    if segs is None:
        return math.nan
    names, x = _all_unknowns(params)
    return _simulation_error(x, names, segs, params, bias=True, fixed=True, residual=residual)[2]


def _fit_residual(params: VesselParams, est: list[Piece], val: list[Piece], seg_len: int,
                  window: int) -> tuple[VesselParams, dict[str, Any], str | None]:
    """Fit a residual network on ``est``; keep it when it lowers the held-out error of ``val`` by
    ``RESIDUAL_GAIN``; refuse it when it makes the held-out simulation unstable. Returns the vessel (with the
    residual when kept), the record and a note (None when there is nothing to say)."""
    from . import residual as rz

    z, target, seg = _residual_data(est, params, window, seg_len)
    if len(z) < MIN_ROWS:
        return params, {"status": "not fitted", "reason": f"{len(z)} samples, need {MIN_ROWS}"}, \
            f"residual model not fitted: {len(z)} usable samples, need {MIN_ROWS}; log a longer run"
    return judge_residual(params, rz.fit(z, target, seg), val, seg_len, window)


def judge_residual(params: VesselParams, model, val: list[Piece], seg_len: int,
                   window: int) -> tuple[VesselParams, dict[str, Any], str | None]:
    """Keep, drop or refuse the residual ``model`` on the held-out pieces ``val`` (see :func:`_fit_residual`)."""
    from . import residual as rz

    record: dict[str, Any] = {"kind": "mlp", **rz.fit_summary(model)}
    segs = _segments(val, seg_len, window, params.a, params.b, params.dead_band)
    if segs is None:
        return params, {**record, "status": "not kept", "reason": "no held-out segment to score it on"}, \
            "residual model not kept: no held-out segment to score it on (lower --segment-s or log longer)"
    names, x = _all_unknowns(params)
    with np.errstate(all="ignore"):  # open loop from each segment's logged start: does it stay near the data?
        sim = _simulate(x, segs, params, names, model)
    top = np.abs(segs["meas"]).max(axis=(0, 1))
    reach = np.where(np.isfinite(sim), np.abs(sim), np.inf).max(axis=(0, 1))
    if np.any(reach > RESIDUAL_RANGE * top + 1e-3):
        i = int(np.argmax(reach / (top + 1e-9)))
        shown = "overflows" if not np.isfinite(reach[i]) else f"reaches {reach[i]:.3g} against {top[i]:.3g} logged"
        record.update(status="refused: unstable", reason=f"held-out {CHANNELS[i]} {shown}")
        return params, record, (f"warning: residual model refused: it makes the model unstable over the held-out "
                                f"horizon ({CHANNELS[i]} {shown} in {seg_len} steps); the vessel file is written "
                                "without it")
    before = _heldout_score(params, val, seg_len, window)
    record.update(heldout_error_without=before)
    if not before > RESIDUAL_FLOOR:
        record.update(status="not kept", reason=f"held-out error {before:.3g}: below {RESIDUAL_FLOOR:g}, nothing left")
        return params, record, (f"residual model not kept: the grey-box model already explains the held-out logs "
                                f"(multi-step error {before:.3g} of their variance, under {RESIDUAL_FLOOR:g})")
    after = _heldout_score(params, val, seg_len, window, model)
    record.update(heldout_error_with=after)
    if not after < (1 - RESIDUAL_GAIN) * before:
        record.update(status="not kept", reason=f"held-out error {before:.4g} -> {after:.4g}, not "
                                                f"{100 * RESIDUAL_GAIN:g} % lower")
        return params, record, (f"residual model not kept: it does not lower the held-out multi-step error by "
                                f"{100 * RESIDUAL_GAIN:g} % ({before:.4g} -> {after:.4g}); the grey-box model "
                                "explains these logs")
    record.update(status="kept", reason=f"held-out error {before:.4g} -> {after:.4g} "
                                        f"({100 * (1 - after / before):.0f} % lower)")
    return replace(params, residual=model), record, (f"residual model kept: the held-out multi-step error falls "
                                                     f"{100 * (1 - after / before):.0f} % ({before:.4g} -> "
                                                     f"{after:.4g})")


def identify(paths: Sequence[str | Path], *, a: float = 0.45, b: float = 0.90, f_max: float = 6.0,
             method: str = "simulation", validation_fraction: float = 0.2, segment_s: float = 10.0,
             window: int = 15, model: str = "auto", bias: bool = True, max_delay: int = DEFAULT_MAX_DELAY,
             measured: str = "auto", lag: str = "auto", actuator: bool = True,
             target_width: float = 0.1, residual: str = "none") -> IdentificationResult:
    """Identify M and D (and what else the data supports) from Parquet logs.

    Parameters
    ----------
    paths : log files (each needs ``t, u, v, r, f1..f4``; ``current_u/current_v`` used if present)
    a, b : thruster lever arms [m] (known)
    f_max : thrust limit written into the vessel [N]
    method : ``"equation"`` (stage 1 only) or ``"simulation"`` (stage 1 then 2)
    validation_fraction : share of each file (its end) held out for validation
    segment_s : length of the segments [s] (simulation error, bias force, error clusters)
    window : Savitzky–Golay window [samples], odd
    model : ``"linear"``, ``"quadratic"`` (adds dq11..dq33) or ``"auto"`` (quadratic when a dq is
        over twice its standard error and the stage-1 fit lowers the held-out NRMSE by 1 %)
    bias : estimate a body-frame bias force per segment
    max_delay : largest input delay [steps] tried
    measured : ``"auto"`` (``u_meas, v_meas, r_meas`` when a log has them), ``"yes"`` or ``"no"``
    lag : ``"auto"`` (a first-order thrust lag when it predicts the held-out data better), ``"yes"`` or ``"no"``
    actuator : identify the actuator (lag with the delay, dead band); False assumes ideal thrusters (no lag,
        no dead band, reported so) and keeps the delay search without lag: faster, for M and D alone
    target_width : the relative half-width of the 95 % intervals :attr:`IdentificationResult.log_needed`
        sizes the log for (0.1: estimate +- 10 %)
    residual : ``"mlp"``: fit a learned residual force on the grey-box model's residuals
        (:mod:`asvctl.residual`), kept when it lowers the held-out multi-step error by 2 %
        (``params.residual``; the record in :attr:`IdentificationResult.residual`)

    Raises
    ------
    InputError, LogFormatError : bad options or files
    IdentificationError : too little data or too little excitation
    """
    from . import checks

    if method not in METHODS:
        raise InputError(f"unknown method '{method}'; use equation or simulation", argument="method")
    if model not in MODELS:
        raise InputError(f"unknown model '{model}'; use one of {', '.join(MODELS)}", argument="model")
    if lag not in LAGS:
        raise InputError(f"lag must be auto, yes or no, got {lag!r}", argument="lag")
    if residual not in RESIDUALS:
        raise InputError(f"unknown residual model '{residual}'; use none or mlp", argument="residual")
    if measured not in MEASURED:
        raise InputError(f"measured must be auto, yes or no, got {measured!r}", argument="measured")
    checks.number("a", a, low=0.0, low_open=True, high=100.0)
    checks.number("b", b, low=0.0, low_open=True, high=100.0)
    checks.number("f_max", f_max, low=0.0, low_open=True, high=1e6)
    checks.integer("max_delay", max_delay, low=0, high=20)
    checks.number("segment_s", segment_s, low=1.0, high=3600.0, unit="s")
    checks.number("target_width", target_width, low=0.0, low_open=True, high=10.0)
    if not 0 < validation_fraction < 0.9:
        raise InputError(f"validation_fraction must be in (0, 0.9), got {validation_fraction:g}: the delay, lag "
                         "and drag model are chosen by how well they predict the held-out end of each file",
                         argument="validation_fraction")
    if not paths:
        raise InputError("no log files given; pass one or more Parquet logs")
    base = VesselParams(a=a, b=b, f_max=f_max)
    est, val, files, notes, used_meas = load_pieces(paths, validation_fraction, measured)
    rows = sum(len(pc.t) for pc in est)
    if rows < MIN_ROWS:
        shorter = f" or lower --validation-fraction ({validation_fraction:g} of each file is held out)" \
            if validation_fraction > 0.5 else ""
        raise IdentificationError(f"too little data: {rows} usable rows for estimation, need at least {MIN_ROWS} "
                                  f"({MIN_ROWS / 10:.0f} s at 10 Hz, after the held-out part); log a longer run"
                                  f"{shorter}")
    h = float(np.median(np.diff(est[0].t)))
    seg_len = max(10, int(round(segment_s / h)))
    # the structures are scored by simulating whole held-out segments: one must fit in some file's end
    if not any(len(pc.t) - max_delay > seg_len for pc in val):
        held = (seg_len + max_delay + 1) * h  # [s] the shortest held-out end that holds a segment
        need = math.ceil(held / validation_fraction - 1e-9)
        # raising the fraction helps only if the longest file then still keeps MIN_ROWS for the fit
        longest = max(len(pc.t) for pc in est) * h / (1 - validation_fraction)
        raise_it = " or raise --validation-fraction" if longest - held >= MIN_ROWS * h else ""
        raise IdentificationError(f"no held-out segment: the last {validation_fraction:g} of every file is shorter "
                                  f"than one {seg_len * h:g} s segment (plus {max_delay} steps of delay), which the "
                                  f"delay, lag and drag model are chosen on; log at least {need} s in one file"
                                  f"{raise_it}")
    f_all = np.concatenate([pc.f for pc in est])
    reverse = bool(np.abs(np.clip(f_all, None, 0)).sum() >= REVERSE_MIN_SHARE * np.abs(f_all).sum())
    # ---- the actuator structure: delay and lag, by held-out multi-step simulation error ----------------
    quadratic = model != "linear"
    d0 = _input_delay(est, base, window, max_delay)  # the correlation's peak: a lag smears it (see below)
    # without a lag the delay lies at or beyond the correlation's peak; with one, at or before it, or one step
    # beyond (the smoothed correlation's peak can fall a step short: the river plant, 2 steps and a 0.15 s lag,
    # peaks at 1, and without (2, lag) among the candidates its delay and lag came out as 1 step and 0.26 s)
    # (no delay found: no lag-free delay to search; a lag, if any, sits at delay 0)
    if not actuator:
        lag = "no"
    pairs = ([(d, False) for d in range(d0, max_delay + 1 if d0 else 1)] if lag != "yes" else []) + \
        ([(d, True) for d in range(0, min(d0 + 1, max_delay) + 1)] if lag != "no" else [])
    tried: list[Candidate] = []
    if method == "simulation" and (len(pairs) > 1 or lag == "yes"):  # equation error only: no simulation at all
        tried = _structures(est, val, base, window, seg_len, quadratic, reverse, pairs, d0)
    structure = _pick(tried, d0)
    if method == "simulation" and (not actuator or lag == "no" or max_delay < DEFAULT_MAX_DELAY):
        said = _actuator_adequacy(est, val, base, window, seg_len, quadratic, reverse, structure, tried,
                                  actuator, lag)
        if said:
            notes.append(said)
    delay, lag_start = structure.delay, structure.lag_s
    with_lag = structure.lag
    est_d = [_shift(pc, delay) for pc in est if len(pc.t) - delay >= 15]
    val_d = [_shift(pc, delay) for pc in val if len(pc.t) - delay >= 15] or est_d
    # ---- stage 1: equation error (through the structure's lag, if any) ---------------------------------------
    stage1_lag = lag_start if with_lag else 0.0
    design = _design(est_d, base, window, seg_len, quadratic=quadratic, reverse=reverse, lag=stage1_lag)
    x_eq, se_eq, cond, res_rms, As = _equation_error(design, bias)
    _check_excitation(design.y, f_max, cond)
    if cond > MAX_CONDITION:
        _, _, vt = np.linalg.svd(As[:, :6])
        weak = [THETA_NAMES[i] for i in np.flatnonzero(np.abs(vt[-1]) > 0.3)]
        raise IdentificationError(f"too little excitation: {', '.join(weak)} cannot be identified "
                                  f"(condition number {cond:.3g}); log a run that excites surge, sway and yaw "
                                  "(e.g. asvctl track --controller excitation)")
    if np.any(x_eq[:6] <= 0):
        bad = [THETA_NAMES[i] for i in np.flatnonzero(x_eq[:6] <= 0)]
        raise IdentificationError(f"equation-error fit gave non-positive {', '.join(bad)}; "
                                  "the data do not fit the model (check units, thruster order f1..f4 and a, b)")
    names = design.names
    x_eq = _nonnegative_drag(x_eq, names)
    if delay:
        notes.append(f"input delay: {delay} step(s) ({delay * h:g} s) between a logged thrust and the velocity "
                     "it drives (actuation plus measurement delay)")

    def vessel(xv, nm):  # a stage-1 estimate as a vessel, with the structure's lag
        if with_lag:
            xv, nm = np.concatenate([xv, [lag_start]]), [*nm, "thrust_lag"]
        return _vessel(base, xv, nm, delay)

    chosen = "quadratic" if quadratic else "linear"
    if model == "auto":  # quadratic drag only when it is significant and the held-out data ask for it
        significant = any(x_eq[names.index(n)] > 2 * se_eq[names.index(n)] for n in QUAD_NAMES)
        design_l = _design(est_d, base, window, seg_len, quadratic=False, reverse=reverse, lag=stage1_lag)
        xl, sel, *_ = _equation_error(design_l, bias)
        better = max(_validate(vessel(x_eq, names), val_d, seg_len, window).values()) < \
            (1 - QUAD_GAIN) * max(_validate(vessel(xl, design_l.names), val_d, seg_len, window).values())
        if not (significant and better):
            chosen, names, x_eq, se_eq = "linear", design_l.names, xl, sel
    elif model == "linear":  # structural adequacy: would the richer drag model the user ruled out predict better?
        design_q = _design(est_d, base, window, seg_len, quadratic=True, reverse=reverse, lag=stage1_lag)
        xq, seq, *_ = _equation_error(design_q, bias)
        xq = _nonnegative_drag(xq, design_q.names)
        significant = any(xq[design_q.names.index(n)] > 2 * seq[design_q.names.index(n)] for n in QUAD_NAMES)
        err_l = max(_validate(vessel(x_eq, names), val_d, seg_len, window).values())
        err_q = max(_validate(vessel(xq, design_q.names), val_d, seg_len, window).values())
        if significant and err_q < (1 - ADEQUACY_GAIN) * err_l:
            notes.append(f"warning: poor held-out fit for this structure: quadratic drag, which --model linear "
                         f"rules out, lowers the held-out NRMSE by {100 * (1 - err_q / err_l):.0f} % "
                         f"({err_l:.3f} -> {err_q:.3f}); the intervals assume the linear drag is right: "
                         "identify with --model auto (docs/identification.md)")
    x_start, names_fit = x_eq, names
    if with_lag:
        x_start, names_fit = np.concatenate([x_eq, [max(lag_start, 1e-3)]]), [*names, "thrust_lag"]
    # ---- the dead band: a profile over candidate values (it is not smooth in the fit) ----------------------
    segs = _segments(est_d, seg_len, window, a, b)
    warm = structure.x if structure.x is not None and len(structure.x) == len(names_fit) else x_start
    band = (_dead_band(est_d, base, window, seg_len, names_fit, warm, segs)
            if segs is not None and method == "simulation" and actuator else None)
    dead_band = band.value if band is not None and band.status == "estimated" else 0.0
    # ---- stage 2: simulation error ----------------------------------------------------------------
    x, se = x_start, np.concatenate([se_eq, [math.nan]]) if with_lag else se_eq
    if dead_band > 0:
        segs = _segments(est_d, seg_len, window, a, b, dead_band)
    if method == "simulation" and segs is not None:
        # a stage-1 residual this small means noise-free, undisturbed data: no bias to estimate in stage 2
        # (it only slows the fit down there: the bias and the initial state of a segment are then near-collinear)
        clean = res_rms < CLEAN_RESIDUAL
        if clean and bias:
            notes.append(f"clean data (equation-error residual {res_rms:.3f} < {CLEAN_RESIDUAL:g}): no bias force "
                         "in the simulation-error stage")
        x, se, _ = _simulation_error(x_start, names_fit, segs, base, bias and not clean)
        se, also = _structure_spread(x, se, names_fit, structure, tried, est, base, window, seg_len, dead_band,
                                     bias and not clean, h)
        if also:
            notes.append("the intervals also cover " + "; ".join(also) + f": held-out errors within "
                         f"{100 * STRUCTURE_TOL:.0f} % of the chosen structure's, which these logs do not separate "
                         "from it (docs/identification.md)")
    elif method == "simulation":
        notes.append(f"no piece is longer than one {segment_s:g} s segment: equation-error estimate only")
    names = names_fit
    params = _vessel(base, x, names, delay, dead_band)
    nrmse = _validate(params, val_d, seg_len, window)
    extra = {n: (float(v), float(e)) for n, v, e in zip(names, x, se) if n not in THETA_NAMES}
    if "reverse_efficiency" in extra:  # written into the vessel file only when the data show an asymmetry
        e, e_se = extra["reverse_efficiency"]
        if abs(1.0 - e) <= 2 * e_se:
            params = replace(params, reverse_efficiency=1.0)
            notes.append(f"reverse efficiency {e:.3f} ± {e_se:.3f} is not distinguishable from 1: 1 written")
    residual_record: dict[str, Any] = {}
    if residual == "mlp":
        params, residual_record, said = _fit_residual(params, est_d, val_d, seg_len, window)
        if said:
            notes.append(said)
        if params.residual is not None:
            nrmse = _validate(params, val_d, seg_len, window)
    ambiguous = _ambiguous(structure, tried, h)
    # 95 % intervals: Student t with G - 1 degrees of freedom for G clusters (segments), the small-sample
    # correction of cluster-robust standard errors (1.96 only as G grows)
    from scipy.special import stdtrit

    clusters = (segs["nu0"].shape[0] if method == "simulation" and segs is not None
                else int(max(sg.max() for sg in design.seg)) + 1)
    z95 = float(stdtrit(max(clusters - 1, 1), 0.975))
    record = _actuator_record(params, extra, structure, tried, band, ambiguous, d0, h, lag if actuator else "ideal",
                              z95)
    if ambiguous:
        notes.append(f"warning: these logs cannot tell a thrust lag from a longer delay: the {delay}-step delay written "
                     "stands for both; log steps (asvctl track --controller excitation:signal=multilevel) to "
                     "separate them (docs/identification.md)")
    # the poor-fit test discounts the measurement noise, which no model can explain
    sd = np.concatenate([pc.nu for pc in val_d]).std(0)
    noise = _noise_std(val_d)
    model_nrmse = {c: float(np.sqrt(max(nrmse[c] ** 2 - (noise[i] / sd[i]) ** 2, 0.0))) if sd[i] > 0 else math.nan
                   for i, c in enumerate(CHANNELS)}
    worst = max(model_nrmse, key=lambda c: -1.0 if math.isnan(model_nrmse[c]) else model_nrmse[c])
    if model_nrmse[worst] > POOR_NRMSE:
        notes.append(f"warning: poor held-out fit ({worst} NRMSE after the measurement noise {model_nrmse[worst]:.2f} "
                     f"> {POOR_NRMSE:g}); the model "
                     "does not explain the data: check the lever arms a and b, the thruster order f1..f4, and "
                     "effects the model lacks (dead band, a current that is not logged); wind and "
                     "waves alone raise it to about 0.3 for a right model (docs/identification.md)")
    res = IdentificationResult(params, np.asarray(x[:6]), np.asarray(se[:6]), np.asarray(x_eq[:6]), nrmse, cond,
                               method, files, notes, extra, chosen, delay, bias, used_meas)
    seconds = rows * h
    res.log_needed = log_needed(dict(zip(THETA_NAMES, zip(x[:6], se[:6]))) | extra, seconds, target_width)
    res.nrmse_after_noise = model_nrmse
    res.actuator = record
    res.residual = residual_record
    res.clusters, res.interval_factor = clusters, z95
    res.structures = [{"delay_steps": c.delay, "thrust_lag": c.lag, "lag_s": c.lag_s,
                       "heldout_error": c.heldout if math.isfinite(c.heldout) else None}  # (JSON has no NaN)
                      for c in tried]
    return res


#: dead-band candidates, as fractions of f_max (0 to 0.36 N for the Roboat's 6 N)
DEAD_BAND_GRID = (0.0, 0.005, 0.01, 0.02, 0.04, 0.06)
DEAD_BAND_MIN_SHARE = 0.02  # commands within the grid's range needed to tell a dead band at all
CHI2_95 = 3.841  # 95 % quantile of chi-squared with one degree of freedom


@dataclass
class DeadBand:
    """What the logs say of a dead band: ``status`` is estimated, not distinguishable from 0, or not identifiable."""

    status: str
    value: float
    interval: tuple[float, float]
    share: float  # of the commands with 0 < |f| < the largest candidate
    profile: list[tuple[float, float]]  # (dead band [N], mean squared scaled simulation error)
    reason: str = ""


def _dead_band(pieces, p: VesselParams, window: int, seg_len: int, names, x0, segs, n_segments: int = 16) -> DeadBand:
    """A profile of the simulation error over ``DEAD_BAND_GRID``: one refit per candidate on a subset of segments.

    The 95 % interval holds the candidates whose cost ``J`` satisfies ``S (J - J_min) / J_min <= 3.84``
    with ``S`` the segments of the subset (a likelihood-ratio test that counts each segment, not each
    sample, as one independent observation: residuals within a segment are correlated). A dead band
    only shows in the commands that fall inside it: below ``DEAD_BAND_MIN_SHARE`` of them it is not
    identifiable from the log.
    """
    f = np.concatenate([pc.f for pc in pieces])
    top = DEAD_BAND_GRID[-1] * p.f_max
    share = float(np.mean((np.abs(f) > 0) & (np.abs(f) < top)))
    if share < DEAD_BAND_MIN_SHARE:
        return DeadBand("not identifiable", 0.0, (math.nan, math.nan), share, [],
                        f"only {100 * share:.1f} % of the commands lie within ±{top:g} N, where a dead band would show "
                        "(log a run with small commands too)")
    S = min(n_segments, segs["nu0"].shape[0])
    profile = []
    for g in DEAD_BAND_GRID:
        sub = _first_segments(_segments(pieces, seg_len, window, p.a, p.b, g * p.f_max), S)
        *_, cost = _simulation_error(x0, names, sub, p, bias=False)
        profile.append((g * p.f_max, cost))
    costs = np.array([c for _, c in profile])
    k = int(np.argmin(costs))
    inside = [v for v, c in profile if S * (c - costs[k]) / costs[k] <= CHI2_95]
    interval = (min(inside), max(inside))
    value = profile[k][0]
    if interval[0] == 0.0:
        upto = (f"up to at least {interval[1]:.3g} N (the largest tried)" if interval[1] == profile[-1][0]
                else f"up to {interval[1]:.3g} N")
        return DeadBand("not distinguishable from 0", 0.0, interval, share, profile,
                        f"a dead band {upto} fits these logs as well as none within the test's power "
                        f"({S} segments as independent observations)")
    return DeadBand("estimated", value, interval, share, profile)


def _actuator_record(params: VesselParams, extra: dict, structure: Candidate, tried: list[Candidate],
                     band: DeadBand | None, ambiguous: bool, d0: int, h: float, lag_option: str,
                     z: float = 1.96) -> dict[str, dict]:
    """Per actuator effect: estimated (with an interval ``estimate +- z se``), not distinguishable from neutral, or
    not identifiable."""
    rec: dict[str, dict] = {}
    lagged = [c for c in tried if c.lag]
    if structure.lag:
        v, se = extra["thrust_lag"]
        rec["thrust_lag"] = {"status": "estimated", "estimate": v, "standard_error": se,
                             "interval_95": [max(v - z * se, 0.0), v + z * se], "unit": "s"}
    elif lagged:
        best = min(lagged, key=lambda c: c.heldout)
        if best.lag_s < 0.5 * h:
            why = (f"the best fit with a lag finds {best.lag_s:.3g} s (under half a step), and predicts the held-out "
                   f"data no better (error {best.heldout:.4g} vs {structure.heldout:.4g})")
        else:
            why = (f"the best structure with a lag ({best.lag_s:.3g} s, delay {best.delay}) predicts the held-out "
                   f"data no better than the one without (error {best.heldout:.4g} vs {structure.heldout:.4g}, "
                   f"within {LAG_GAIN:.0%}); steps tell a lag from a delay: log "
                   "`asvctl track --controller excitation:signal=multilevel`")
        rec["thrust_lag"] = {"status": "not distinguishable from 0", "estimate": 0.0, "unit": "s", "reason": why}
    else:
        rec["thrust_lag"] = {"status": "not identifiable", "unit": "s",
                             "reason": "excluded by lag=no (--lag no)" if lag_option == "no" else
                             "assumed none: ideal thrusters assumed (--no-actuator)" if lag_option == "ideal" else
                             "no structure with a lag was fitted: the logs show no input delay to trade it against"}
    why = ("actuation plus measurement delay: a log of commands and measured velocities cannot tell them apart")
    if ambiguous:
        why += ("; with no lag told apart, it stands for delay and lag together (an equivalent dead time): a "
                "multilevel excitation log separates them")
    rec["input_delay"] = {"status": "estimated", "estimate": structure.delay, "unit": "steps",
                          "seconds": round(structure.delay * h, 9), "written_as": "actuation_delay",
                          "reason": why, "correlation_peak": d0}
    rec["measurement_delay"] = {"status": "not identifiable", "unit": "steps",
                                "reason": "inside the input delay (written as actuation_delay)"}
    if band is None:
        rec["dead_band"] = {"status": "not identifiable", "unit": "N",
                            "reason": "assumed none: ideal thrusters assumed (--no-actuator)" if lag_option == "ideal"
                            else "no simulation-error fit (method equation, or no piece as long as a segment)"}
    else:
        rec["dead_band"] = {"status": band.status, "estimate": band.value, "unit": "N",
                            "share_of_small_commands": band.share,
                            **({"interval_95": list(band.interval)} if band.profile else {}),
                            **({"profile": [[v, c] for v, c in band.profile]} if band.profile else {}),
                            **({"reason": band.reason} if band.reason else {})}
    if "reverse_efficiency" in extra:
        v, se = extra["reverse_efficiency"]
        rec["reverse_efficiency"] = {"status": "estimated" if params.reverse_efficiency != 1.0 else
                                     "not distinguishable from 1", "estimate": v, "standard_error": se,
                                     "interval_95": [v - z * se, min(v + z * se, 1.0)]}
    else:  # reverse efficiency is a fit unknown whenever the logs reverse the thrusters enough
        rec["reverse_efficiency"] = {"status": "not identifiable",
                                     "reason": f"reverse thrust carries under {REVERSE_MIN_SHARE:.0%} of the thrust in "
                                               "these logs"}
    return rec


def _actuator_adequacy(est, val, base: VesselParams, window: int, seg_len: int, quadratic: bool, reverse: bool,
                       structure: Candidate, tried: list[Candidate], actuator: bool, lag: str) -> str:
    """The structural-adequacy check of an actuator the options ruled out (``actuator=False``, ``lag="no"``, a
    smaller ``max_delay``): the whole (delay, lag) search is run as ``actuator=True`` would run it, and a
    structure it finds that predicts the held-out data ``ADEQUACY_GAIN`` better than the one kept is a warning
    (the rule the drag model's check uses). Returns the warning, or "" when the ruled-out structures do not
    predict better."""
    d0 = _input_delay(est, base, window, DEFAULT_MAX_DELAY)
    pairs = sorted({(structure.delay, structure.lag), *((d, False) for d in range(d0, DEFAULT_MAX_DELAY + 1)),
                    *((d, True) for d in range(0, min(d0 + 1, DEFAULT_MAX_DELAY) + 1))})
    full = _structures(est, val, base, window, seg_len, quadratic, reverse, pairs, d0)
    kept = [c for c in full if c.delay == structure.delay and c.lag == structure.lag]  # the structure kept
    if not kept or not full:
        return ""
    best = min(full, key=lambda c: c.heldout)
    if (best.delay, best.lag) == (kept[0].delay, kept[0].lag) or not best.heldout < (1 - ADEQUACY_GAIN) * kept[0].heldout:
        return ""
    what = f"a {best.delay}-step delay" + (f" with a thrust lag of about {best.lag_s:.2f} s" if best.lag else "")
    option = "--no-actuator" if not actuator else ("--lag no" if lag == "no" else "--max-delay")
    return (f"warning: poor held-out fit for this structure: {what}, which {option} rules out, predicts the "
            f"held-out data with {100 * best.heldout / kept[0].heldout:.0f} % of the simulation error of the one "
            "kept; the intervals assume the actuator kept is right: identify with the actuator "
            "(docs/identification.md)")


def _structure_spread(x: np.ndarray, se: np.ndarray, names: list[str], structure: Candidate,
                      tried: list[Candidate], est: list[Piece], base: VesselParams, window: int, seg_len: int,
                      dead_band: float, bias: bool, h: float) -> tuple[np.ndarray, list[str]]:
    """Standard errors that carry the structure choice: every other (delay, lag) structure whose held-out
    error is within ``STRUCTURE_TOL`` of the chosen one's is fitted as the chosen one was (all segments,
    same dead band), and each unknown's ``se`` grows until ``x +- z se`` (z = 2) holds that structure's
    interval ``x_c +- z se_c`` too. Returns the standard errors and what was covered, for the notes.

    Measured on the structure table of docs/identification.md: the misses of right structures were fits
    whose delay and lag traded against each other (3 steps + 0.37 s chosen for 2 steps + 0.5 s, held-out
    errors 1.7 % apart), so an interval conditioned on the chosen delay held the truth for 2 of 6.
    """
    def kind(c: Candidate):
        return c.delay, bool(c.lag and c.lag_s >= 0.5 * h)

    close = [c for c in tried if math.isfinite(c.heldout) and c.heldout <= (1 + STRUCTURE_TOL) * structure.heldout
             and kind(c) != kind(structure)]
    seen, se, also = {kind(structure)}, se.copy(), []
    start = dict(zip(names, x))
    for c in sorted(close, key=lambda c: c.heldout):
        if kind(c) in seen:
            continue
        seen.add(kind(c))
        pcs = [_shift(pc, c.delay) for pc in est if len(pc.t) - c.delay >= 15]
        segs = _segments(pcs, seg_len, window, base.a, base.b, dead_band)
        if segs is None:
            continue
        names_c = [n for n in names if n != "thrust_lag"] + (["thrust_lag"] if c.lag else [])
        guess = {**start, "thrust_lag": max(c.lag_s, 1e-3)}
        x_c, se_c, _ = _simulation_error(np.array([guess[n] for n in names_c]), names_c, segs, base, bias)
        for i, n in enumerate(names):
            if n in names_c and math.isfinite(se[i]):
                j = names_c.index(n)
                se[i] = max(se[i], (abs(x_c[j] - x[i]) + 2.0 * se_c[j]) / 2.0)
        also.append(f"a {c.delay}-step delay" + (f" with a {c.lag_s:.2f} s lag" if kind(c)[1] else " without lag")
                    + f" (held-out error +{100 * (c.heldout / structure.heldout - 1):.1f} %)")
    return se, also


def _ambiguous(structure: Candidate, tried: list[Candidate], h: float) -> bool:
    """True when a structure with a real lag (half a step or more) at another delay predicts the held-out data
    as well as the chosen one without lag: the logs cannot tell the two apart (a multisine below 0.5 Hz)."""
    return not structure.lag and any(c.lag and c.lag_s >= 0.5 * h and c.delay != structure.delay
                                     and c.heldout <= (1 + LAG_GAIN) * structure.heldout for c in tried)


def log_needed(estimates: dict[str, tuple[float, float]], seconds: float, target: float) -> dict[str, dict]:
    """How long an estimation log each parameter's 95 % interval needs to be ``+- target`` of its estimate.

    A standard error falls as one over the square root of the data (segments are the independent
    units), so ``T_needed = T (1.96 se / (target |estimate|))^2``, with this log's ``T``: a planning
    figure for the next experiment under the same excitation and disturbances, not a promise.
    """
    out = {}
    for name, (value, se) in estimates.items():
        if not (math.isfinite(value) and math.isfinite(se)) or value == 0:
            continue
        width = 1.96 * se / abs(value)
        need = seconds * (width / target) ** 2
        out[name] = {"relative_half_width": width, "seconds_needed": need, "target": target,
                     "enough": bool(width <= target)}
    return out


def _pick(tried: list[Candidate], d0: int) -> Candidate:
    """The structure to keep: the lowest held-out error, unless one without lag is within ``LAG_GAIN`` of it.

    A lag is one parameter more; it is kept only when it predicts the held-out data better by that
    margin (the same rule as quadratic drag's). No candidates: the cross-correlation delay, no lag.
    """
    if not tried:
        return Candidate(d0, False, 0.0, math.nan)
    best = min(tried, key=lambda c: c.heldout)
    plain = [c for c in tried if not c.lag]
    if best.lag and plain:
        simple = min(plain, key=lambda c: c.heldout)
        if simple.heldout <= (1 + LAG_GAIN) * best.heldout:
            return simple
    return best


def _check_excitation(y: list[np.ndarray], f_max: float, cond: float) -> None:
    """Name the parameters of a channel whose input force is (almost) never applied."""
    names = {"surge": ("m11", "d11"), "sway": ("m22", "d22"), "yaw": ("m33", "d33")}
    for (channel, params), yi in zip(names.items(), y):
        rms = float(np.sqrt(np.mean(yi ** 2)))
        if rms < 0.01 * f_max:
            raise IdentificationError(
                f"too little excitation in {channel} (input RMS {rms:.3g}): {', '.join(params)} cannot be identified "
                f"(condition number {cond:.3g}); log a run that excites surge, sway and yaw "
                "(e.g. asvctl track --controller excitation)")


