"""Least-squares identification of M and D from Parquet logs (SPEC §7).

Unknowns ``theta = (m11, m22, m33, d11, d22, d33)``; ``a``, ``b`` (hence B) are
known. Two stages:

1. **Equation error.** Velocities are differentiated with a Savitzky–Golay
   filter, and every other signal (velocities, their products, the thrust
   force) is passed through the *same* smoothing filter, so the linear model
   ``M nu_dot + C(nu) nu_r + D nu_r = B f`` stays consistent after filtering.
   The model is linear in theta: one linear least-squares solve.
2. **Simulation error** (``method="simulation"``, default). The body-velocity
   model is simulated (RK4, thrust held per step) over short segments, each
   started from the smoothed logged velocity (multiple shooting), and
   ``scipy.optimize.least_squares(method="trf")`` minimises the velocity error
   with bounds theta > 0, starting from stage 1.

Each file is its own set of segments: nothing is differentiated or simulated
across a file boundary or a gap in ``t``. The last ``validation_fraction`` of
each file is held out for the normalised RMSE per channel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .errors import IdentificationError, InputError
from .logs import IDENTIFY_REQUIRED, read_log
from .model import VesselParams, body_rhs, rk4

THETA_NAMES = ("m11", "m22", "m33", "d11", "d22", "d33")
CHANNELS = ("u", "v", "r")
MIN_ROWS = 300  # 30 s at 10 Hz for estimation
MAX_CONDITION = 1e4
POOR_NRMSE = 0.3  # held-out NRMSE above which the fit is reported as poor (good fits of noisy logs here: below 0.2)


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
        The identified vessel (a, b, f_max as given).
    theta, stderr : ndarray (6,)
        Estimates and their standard errors, in ``THETA_NAMES`` order.
    theta_equation : ndarray (6,)
        The equation-error (stage 1) estimate.
    nrmse : dict
        Held-out normalised RMSE (RMSE / std of the channel) of the simulated u, v, r.
    condition_number : float
        Of the column-scaled equation-error regressor.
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

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "estimates": dict(zip(THETA_NAMES, map(float, self.theta))),
            "standard_errors": dict(zip(THETA_NAMES, map(float, self.stderr))),
            "equation_error_estimates": dict(zip(THETA_NAMES, map(float, self.theta_equation))),
            "validation_nrmse": self.nrmse,
            "condition_number": self.condition_number,
            "files": self.files,
            "notes": self.notes,
        }


def _split(t: np.ndarray) -> list[slice]:
    """Contiguous slices of ``t`` broken where a step is over 1.5x the median step."""
    d = np.diff(t)
    if d.size == 0:
        return [slice(0, len(t))]
    breaks = np.flatnonzero(d > 1.5 * np.median(d)) + 1
    edges = [0, *breaks.tolist(), len(t)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def load_pieces(paths: Sequence[str | Path], validation_fraction: float):
    """Read logs and split them into estimation and validation pieces (all logs at one sample interval)."""
    est, val, files, notes = [], [], [], []
    have_current = []
    intervals: dict[str, float] = {}
    for path in paths:
        log = read_log(path, required=IDENTIFY_REQUIRED, allow_nan=True)
        df = log.data
        if len(df) > 1:
            intervals[str(path)] = float(np.median(np.diff(df["t"].to_numpy(float))))
        cols = [*IDENTIFY_REQUIRED] + [c for c in ("current_u", "current_v") if c in df]
        nan = df[cols].isna().any(axis=1).to_numpy()
        if nan.any():
            notes.append(f"{path}: dropped {int(nan.sum())} row(s) with NaN values")
            df = df[~nan]
        cur_cols = "current_u" in df and "current_v" in df
        have_current.append(cur_cols)
        t = df["t"].to_numpy(float)
        nu = df[["u", "v", "r"]].to_numpy(float)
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
    return est, val, files, notes


def _regressors(pc: Piece, p: VesselParams, window: int):
    """Filtered equation-error rows: returns (A (3n, 6), y (3n,)) for theta in THETA_NAMES order."""
    from scipy.signal import savgol_filter

    n = len(pc.t)
    w = min(window, n if n % 2 else n - 1)
    order = min(3, w - 1)
    h = float(np.median(np.diff(pc.t)))
    sm = lambda x: savgol_filter(x, w, order, axis=0)  # noqa: E731
    acc = savgol_filter(pc.nu, w, order, deriv=1, delta=h, axis=0)
    u, v, r = pc.nu.T
    cu, cv = (pc.cur.T if pc.cur is not None else (0.0, 0.0))
    ur, vr = u - cu, v - cv
    # thrust is held over [t_k, t_k+1): the force at sample k is the mean of the two sides
    f = pc.f.copy()
    f[1:] = 0.5 * (pc.f[1:] + pc.f[:-1])
    X = f[:, 0] + f[:, 1]
    Y = f[:, 2] + f[:, 3]
    N = 0.5 * p.a * (f[:, 0] - f[:, 1]) + 0.5 * p.b * (f[:, 2] - f[:, 3])
    z = np.zeros(n)
    # X: m11 u' - m22 v r + d11 ur = X ;  Y: m22 v' + m11 u r + d22 vr = Y
    # N: m33 r' + m22 v ur - m11 u vr + d33 r = N
    ax = np.column_stack([acc[:, 0], -sm(v * r), z, sm(ur), z, z])
    ay = np.column_stack([sm(u * r), acc[:, 1], z, z, sm(vr), z])
    an = np.column_stack([-sm(u * vr), sm(v * ur), acc[:, 2], z, z, sm(r)])
    # trim the filter's edge transients
    k = w // 2
    keep = slice(k, n - k) if n > 2 * k + 2 else slice(0, n)
    return [a[keep] for a in (ax, ay, an)], [sm(x)[keep] for x in (X, Y, N)]


def _simulate(theta: np.ndarray, segs: dict[str, np.ndarray], p: VesselParams) -> np.ndarray:
    """Simulate all segments at once: returns velocities (L, S, 3) for L steps of S segments."""
    q = p.with_theta(theta)
    nu0, tau, cur, h = segs["nu0"], segs["tau"], segs["cur"], segs["h"]
    L = tau.shape[0]
    x = [nu0[:, 0], nu0[:, 1], nu0[:, 2]]
    out = np.empty((L, nu0.shape[0], 3))
    for k in range(L):
        out[k, :, 0], out[k, :, 1], out[k, :, 2] = x
        tk = tau[k]
        c = None if cur is None else cur[k]
        x = rk4(x, h[k], tk, tk, tk, c, q, np, deriv=body_rhs)
    return out


def _segments(pieces: list[Piece], length: int, window: int, a: float, b: float) -> dict[str, np.ndarray] | None:
    """Cut pieces into equal segments of ``length`` steps for the batched simulation."""
    from scipy.signal import savgol_filter

    nu0, f, cur, meas, h = [], [], [], [], []
    any_cur = any(pc.cur is not None for pc in pieces)
    for pc in pieces:
        n = len(pc.t)
        w = min(window, n if n % 2 else n - 1)
        smooth = savgol_filter(pc.nu, w, min(3, w - 1), axis=0)
        dt = np.diff(pc.t)
        # the body-frame current turns with the vessel within a step: use the step's mean
        cur_mid = None if pc.cur is None else np.concatenate([0.5 * (pc.cur[1:] + pc.cur[:-1]), pc.cur[-1:]])
        for s in range(0, n - length, length):
            sl = slice(s, s + length)
            nu0.append(smooth[s])
            f.append(pc.f[sl])
            c = cur_mid[sl] if cur_mid is not None else np.zeros((length, 2))
            cur.append(c)
            meas.append(pc.nu[sl])
            h.append(dt[sl])
    if not nu0:
        return None
    hh = np.stack(h, axis=1)  # (L, S)
    ff = np.stack(f, axis=0).transpose(1, 0, 2)  # (L, S, 4)
    # thrust force per step, (L, 3, S): a and b are known, so this is fixed for the whole fit
    tau = np.stack([ff[..., 0] + ff[..., 1], ff[..., 2] + ff[..., 3],
                    0.5 * a * (ff[..., 0] - ff[..., 1]) + 0.5 * b * (ff[..., 2] - ff[..., 3])], axis=1)
    return {"nu0": np.array(nu0), "tau": tau,
            "cur": np.stack(cur, axis=0).transpose(1, 2, 0) if any_cur else None,
            "meas": np.stack(meas, axis=0).transpose(1, 0, 2), "h": hh}


def identify(paths: Sequence[str | Path], *, a: float = 0.45, b: float = 0.90, f_max: float = 6.0,
             method: str = "simulation", validation_fraction: float = 0.2, segment_s: float = 10.0,
             window: int = 15) -> IdentificationResult:
    """Identify ``(m11, m22, m33, d11, d22, d33)`` from Parquet logs.

    Parameters
    ----------
    paths : log files (each needs ``t, u, v, r, f1..f4``; ``current_u/current_v`` used if present)
    a, b : thruster lever arms [m] (known)
    f_max : thrust limit written into the vessel [N]
    method : ``"equation"`` (stage 1 only) or ``"simulation"`` (stage 1 then 2)
    validation_fraction : share of each file (its end) held out for validation
    segment_s : length of the simulation-error segments [s]
    window : Savitzky–Golay window [samples], odd

    Raises
    ------
    InputError, LogFormatError : bad options or files
    IdentificationError : too little data or too little excitation
    """
    from . import checks

    if method not in ("equation", "simulation"):
        raise InputError(f"unknown method '{method}'; use equation or simulation")
    checks.number("a", a, low=0.0, low_open=True, high=100.0)
    checks.number("b", b, low=0.0, low_open=True, high=100.0)
    checks.number("f_max", f_max, low=0.0, low_open=True, high=1e6)
    if not 0 <= validation_fraction < 0.9:
        raise InputError(f"validation_fraction must be in [0, 0.9), got {validation_fraction:g}",
                         argument="validation_fraction")
    if not paths:
        raise InputError("no log files given; pass one or more Parquet logs")
    base = VesselParams(a=a, b=b, f_max=f_max)
    est, val, files, notes = load_pieces(paths, validation_fraction)
    rows = sum(len(pc.t) for pc in est)
    if rows < MIN_ROWS:
        raise IdentificationError(f"too little data: {rows} usable rows for estimation, need at least {MIN_ROWS} "
                                  f"({MIN_ROWS / 10:.0f} s at 10 Hz); log a longer run")
    # ---- stage 1: equation error ------------------------------------------------
    blocks = [_regressors(pc, base, window) for pc in est]
    A = [np.concatenate([bl[0][i] for bl in blocks]) for i in range(3)]
    y = [np.concatenate([bl[1][i] for bl in blocks]) for i in range(3)]
    # weight each channel by the size of its input, so the three equations count alike
    wts = [1.0 / max(np.sqrt(np.mean(yi ** 2)), 1e-12) for yi in y]
    Aw = np.concatenate([Ai * wi for Ai, wi in zip(A, wts)])
    yw = np.concatenate([yi * wi for yi, wi in zip(y, wts)])
    scale = np.linalg.norm(Aw, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    As = Aw / scale
    sv = np.linalg.svd(As, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 1e-300 else math.inf
    _check_excitation(y, f_max, cond)
    if cond > MAX_CONDITION:
        _, _, vt = np.linalg.svd(As)
        weak = [THETA_NAMES[i] for i in np.flatnonzero(np.abs(vt[-1]) > 0.3)]
        raise IdentificationError(f"too little excitation: {', '.join(weak)} cannot be identified "
                                  f"(condition number {cond:.3g}); log a run that excites surge, sway and yaw "
                                  "(e.g. asvctl track --controller excitation)")
    theta_eq = np.linalg.lstsq(As, yw, rcond=None)[0] / scale
    if np.any(theta_eq <= 0):
        bad = [THETA_NAMES[i] for i in np.flatnonzero(theta_eq <= 0)]
        raise IdentificationError(f"equation-error fit gave non-positive {', '.join(bad)}; "
                                  "the data do not fit the model (check units, thruster order f1..f4 and a, b)")
    theta, stderr = theta_eq, _ls_stderr(As, yw, scale)
    seg_len = max(10, int(round(segment_s / float(np.median(np.diff(est[0].t))))))
    segs = _segments(est, seg_len, window, base.a, base.b)
    if method == "simulation" and segs is not None:
        theta, stderr = _simulation_error(theta_eq, segs, base)
    elif method == "simulation":
        notes.append(f"no piece is longer than one {segment_s:g} s segment: equation-error estimate only")
    params = base.with_theta(theta)
    nrmse = _validate(params, val or est, seg_len, window)
    worst = max(nrmse, key=lambda c: -1.0 if math.isnan(nrmse[c]) else nrmse[c])
    if nrmse[worst] > POOR_NRMSE:
        notes.append(f"warning: poor held-out fit ({worst} NRMSE {nrmse[worst]:.2f} > {POOR_NRMSE:g}); the model "
                     "does not explain the data: check the lever arms a and b, the thruster order f1..f4, and unmodelled "
                     "disturbances (wind, waves, current) in the logs")
    return IdentificationResult(params, theta, stderr, theta_eq, nrmse, cond, method, files, notes)


def _simulation_error(theta0: np.ndarray, segs: dict[str, np.ndarray], base: VesselParams):
    """Stage 2: fit theta and every segment's initial velocity to the logged velocities.

    Estimating the initial states too (true multiple shooting) keeps the
    residuals white under measurement noise, so the Jacobian's standard errors
    mean what they say; the sparsity of the Jacobian keeps it cheap.
    """
    from scipy.optimize import least_squares
    from scipy.sparse import coo_matrix

    meas = segs["meas"]
    L, S, _ = meas.shape
    sd = meas.reshape(-1, 3).std(0)
    sd = np.where(sd > 0, sd, 1.0)

    def resid(x):
        segs["nu0"] = x[6:].reshape(S, 3)
        return ((_simulate(x[:6], segs, base) - meas) / sd).ravel()

    # residual (k, s, c) depends on theta and on segment s's three initial states
    k, s_, c, j = np.meshgrid(np.arange(L), np.arange(S), np.arange(3), np.arange(3), indexing="ij")
    rows = ((k * S + s_) * 3 + c).ravel()
    cols = (6 + s_ * 3 + j).ravel()
    m = L * S * 3
    sparsity = coo_matrix((np.ones(rows.size + 6 * m), (np.concatenate([rows, np.repeat(np.arange(m), 6)]),
                                                        np.concatenate([cols, np.tile(np.arange(6), m)]))),
                          shape=(m, 6 + 3 * S)).tocsr()
    x0 = np.concatenate([theta0, segs["nu0"].ravel()])
    lower = np.concatenate([1e-6 * theta0, np.full(3 * S, -np.inf)])
    sol = least_squares(resid, x0, method="trf", bounds=(lower, np.inf), jac_sparsity=sparsity,
                        x_scale="jac", tr_solver="lsmr")
    J = sol.jac
    JtJ = J.T @ J
    JtJ = JtJ.toarray() if hasattr(JtJ, "toarray") else JtJ
    dof = max(m - J.shape[1], 1)
    s2 = 2 * sol.cost / dof
    try:
        cov = s2 * np.linalg.inv(JtJ)
        stderr = np.sqrt(np.clip(np.diag(cov)[:6], 0, None))
    except np.linalg.LinAlgError:
        stderr = np.full(6, np.nan)
    return sol.x[:6], stderr


def _ls_stderr(As: np.ndarray, yw: np.ndarray, scale: np.ndarray) -> np.ndarray:
    coef, *_ = np.linalg.lstsq(As, yw, rcond=None)
    res = yw - As @ coef
    s2 = res @ res / max(len(yw) - As.shape[1], 1)
    cov = s2 * np.linalg.inv(As.T @ As)
    return np.sqrt(np.diag(cov)) / scale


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


def _validate(params: VesselParams, pieces: list[Piece], seg_len: int, window: int) -> dict[str, float]:
    segs = _segments(pieces, seg_len, window, params.a, params.b)
    if segs is None:
        segs = _segments(pieces, min(len(pc.t) for pc in pieces) - 1, window, params.a, params.b)
    sim = _simulate(params.theta, segs, params)
    err = (sim - segs["meas"]).reshape(-1, 3)
    sd = segs["meas"].reshape(-1, 3).std(0)
    return {c: float(np.sqrt(np.mean(err[:, i] ** 2)) / sd[i]) if sd[i] > 0 else math.nan
            for i, c in enumerate(CHANNELS)}
