"""A learned residual model: the hydrodynamic force the grey-box model lacks (docs/identification.md).

The grey-box model (``M nu_dot + C(nu) nu_r + D nu_r + Dq |nu_r| nu_r = tau``) has the terms a
textbook gives a small hull. What it lacks (cross-coupled and higher-order drag, an asymmetric hull,
a Munk moment) is a smooth function of the velocity through the water. :func:`fit` learns it as a
small network on the residual forces of the logs,

    g(z) = out_scale * (W2 @ (tanh(W1 @ (z / in_scale) + b1) - tanh(b1))),   z = (u_r, v_r, r),

a body-frame force ``(X, Y, N)`` added to ``tau``; ``g(0) = 0`` (no force on a hull at rest in the
water: a constant force is the segment bias's, not the hull's). One hidden layer of ``H`` tanh units:
the force stays bounded (``|g_i| <= out_scale_i * sum_j |W2_ij| * 2``) outside the logged range.

Why the velocity only: thrust-dependent errors are the actuator model's (lag, delay, dead band,
reverse efficiency, identified separately); a residual that took the thrust as an input would learn
the wind the logs do not record as a function of the command.

The weights live in a JSON file of their own (schema ``asvctl.residual/1``) beside the vessel file,
which names it (``"residual": "vessel.residual.json"``); the file holds the formula above, so any
tool reads it without asvctl. The simulator (NumPy backend), the identification's simulation and
the model-based parts (the NMPC and the Kalman filters, through a CasADi expression of the same
network: :func:`casadi_force`) all add it to the model's forces.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .errors import VesselFileError

SCHEMA = "asvctl.residual/1"
HIDDEN = 16  # hidden tanh units: 115 weights for three inputs and outputs
INPUTS = ("u_r", "v_r", "r")
OUTPUTS = ("X", "Y", "N")
FORMULA = "force = out_scale * (W2 @ (tanh(W1 @ (z / in_scale) + b1) - tanh(b1))), z = (u_r, v_r, r)"
MAX_HIDDEN = 256


class ResidualModel:
    """The network of the module docstring; ``path`` is the file it was read from or will be written to."""

    __slots__ = ("in_scale", "out_scale", "W1", "b1", "W2", "path", "fit_record", "digest", "_c0")

    def __init__(self, in_scale, out_scale, W1, b1, W2, path: str = "", fit_record: dict | None = None):
        self.in_scale = np.asarray(in_scale, dtype=float).reshape(3)
        self.out_scale = np.asarray(out_scale, dtype=float).reshape(3)
        self.W1 = np.asarray(W1, dtype=float)
        self.b1 = np.asarray(b1, dtype=float).ravel()
        self.W2 = np.asarray(W2, dtype=float)
        H = self.b1.size
        if self.W1.shape != (H, 3) or self.W2.shape != (3, H) or not 1 <= H <= MAX_HIDDEN:
            raise VesselFileError(f"residual model: W1 must be (H, 3), b1 (H,) and W2 (3, H) with 1 <= H <= "
                                  f"{MAX_HIDDEN}, got {self.W1.shape}, {self.b1.shape}, {self.W2.shape}")
        for name in ("in_scale", "out_scale", "W1", "b1", "W2"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise VesselFileError(f"residual model: {name} holds a non-finite number")
        if np.any(self.in_scale <= 0) or np.any(self.out_scale <= 0):
            raise VesselFileError("residual model: in_scale and out_scale must be positive")
        self.path = str(path)
        self.fit_record = fit_record or {}
        self.digest = hashlib.sha256(self.vector().tobytes()).hexdigest()[:16]
        self._c0 = self.W2 @ np.tanh(self.b1)

    @property
    def hidden(self) -> int:
        return int(self.b1.size)

    def __repr__(self) -> str:
        return f"ResidualModel(hidden={self.hidden}, digest={self.digest}, path={self.path!r})"

    def force(self, ur, vr, r):
        """Body force ``(X, Y, N)`` at relative velocities ``(ur, vr, r)`` (floats or arrays of one shape)."""
        z = np.stack(np.broadcast_arrays(np.asarray(ur, float), np.asarray(vr, float), np.asarray(r, float)))
        shape = z.shape[1:]
        z = z.reshape(3, -1) / self.in_scale[:, None]
        out = self.out_scale[:, None] * (self.W2 @ np.tanh(self.W1 @ z + self.b1[:, None]) - self._c0[:, None])
        out = out.reshape((3, *shape))
        return out[0], out[1], out[2]

    def vector(self) -> np.ndarray:
        """The parameters as one vector (the CasADi expression's input): in_scale, out_scale, W1, b1, W2
        (matrices column-major, as CasADi reshapes)."""
        return np.concatenate([self.in_scale, self.out_scale, self.W1.ravel(order="F"), self.b1,
                               self.W2.ravel(order="F")])

    def to_json(self) -> str:
        doc = {"schema": SCHEMA, "formula": FORMULA, "inputs": list(INPUTS), "outputs": list(OUTPUTS),
               "units": {"inputs": ["m/s", "m/s", "rad/s"], "outputs": ["N", "N", "N m"]},
               "hidden": self.hidden, "in_scale": self.in_scale.tolist(), "out_scale": self.out_scale.tolist(),
               "W1": self.W1.tolist(), "b1": self.b1.tolist(), "W2": self.W2.tolist(), "fit": self.fit_record}
        return json.dumps(doc, indent=1) + "\n"


def vector_size(hidden: int) -> int:
    return 6 + 7 * hidden


def casadi_force(ur, vr, r, vec, hidden: int):
    """The network as a CasADi expression of symbols ``ur, vr, r`` and its parameter vector ``vec``
    (:meth:`ResidualModel.vector`, numeric or symbolic): ``(X, Y, N)``."""
    import casadi as ca

    H = hidden
    in_scale, out_scale = vec[0:3], vec[3:6]
    W1 = ca.reshape(vec[6:6 + 3 * H], H, 3)
    b1 = vec[6 + 3 * H:6 + 4 * H]
    W2 = ca.reshape(vec[6 + 4 * H:6 + 7 * H], 3, H)
    z = ca.vertcat(ur / in_scale[0], vr / in_scale[1], r / in_scale[2])
    out = out_scale * ca.mtimes(W2, ca.tanh(ca.mtimes(W1, z) + b1) - ca.tanh(b1))
    return out[0], out[1], out[2]


def read(path: str | Path) -> ResidualModel:
    """Read and validate a residual file (one-line :class:`VesselFileError` on anything wrong)."""
    from .fileio import read_json_file

    path = Path(path)
    doc = read_json_file(path, "residual model file", VesselFileError,
                         "; a vessel file's residual names a file written by `asvctl identify --residual mlp`")
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        if isinstance(doc, dict) and str(doc.get("schema", "")).startswith("asvctl.residual/"):
            raise VesselFileError(f"residual model file {path} has schema {doc['schema']}; this asvctl reads {SCHEMA}: "
                                  "identify again with this version")
        raise VesselFileError(f"residual model file {path} lacks \"schema\": \"{SCHEMA}\"; is it a residual model?")
    missing = [k for k in ("in_scale", "out_scale", "W1", "b1", "W2") if k not in doc]
    if missing:
        raise VesselFileError(f"residual model file {path} is missing {', '.join(missing)}")
    try:
        arrays = {k: np.asarray(doc[k], dtype=float) for k in ("in_scale", "out_scale", "W1", "b1", "W2")}
    except (TypeError, ValueError):
        raise VesselFileError(f"residual model file {path}: in_scale, out_scale, W1, b1 and W2 must be "
                              "numbers, lists of numbers or lists of lists") from None
    if arrays["in_scale"].shape != (3,) or arrays["out_scale"].shape != (3,):
        raise VesselFileError(f"residual model file {path}: in_scale and out_scale must be three numbers each")
    try:
        return ResidualModel(**arrays, path=str(path), fit_record=doc.get("fit") if isinstance(doc.get("fit"), dict)
                             else None)
    except VesselFileError as exc:
        raise VesselFileError(f"residual model file {path}: {str(exc).removeprefix('residual model: ')}") from None


# ---------------------------------------------------------------------------
# Fitting

def fit(z: np.ndarray, target: np.ndarray, segments: np.ndarray, *, hidden: int = HIDDEN, seed: int = 0,
        steps: int = 1500, weight_decay: float = 1e-3, lr: float = 0.01) -> ResidualModel:
    """Fit the network to residual forces ``target (n, 3)`` at relative velocities ``z (n, 3)``.

    ``segments (n,)`` numbers the segments: each gets a constant bias force of its own, fitted
    with the network (what the grey-box fit gives each segment: the wind and current the log lacks),
    so the network learns what varies with the velocity, not the weather. Each output channel is
    scaled by its target's standard deviation; full-batch Adam with an L2 penalty on the weights;
    deterministic for a seed (CPU).
    """
    import torch

    z = np.asarray(z, dtype=float)
    target = np.asarray(target, dtype=float)
    seg = np.unique(np.asarray(segments), return_inverse=True)[1]
    in_scale = np.where(z.std(0) > 1e-9, z.std(0), 1.0)
    out_scale = np.where(target.std(0) > 1e-9, target.std(0), 1.0)
    gen = torch.Generator().manual_seed(int(seed))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        Z = torch.tensor(z / in_scale, dtype=torch.float64)
        T = torch.tensor(target / out_scale, dtype=torch.float64)
        S = torch.tensor(seg, dtype=torch.long)
        W1 = torch.nn.Parameter(torch.randn(hidden, 3, generator=gen, dtype=torch.float64) / math.sqrt(3))
        b1 = torch.nn.Parameter(0.5 * torch.randn(hidden, generator=gen, dtype=torch.float64))
        W2 = torch.nn.Parameter(torch.zeros(3, hidden, dtype=torch.float64))
        bias = torch.nn.Parameter(torch.zeros(int(seg.max()) + 1 if seg.size else 1, 3, dtype=torch.float64))
        opt = torch.optim.Adam([W1, b1, W2, bias], lr=lr)

        def misfit():  # the scaled network (the module's formula) plus each segment's bias, minus the targets
            return (torch.tanh(Z @ W1.T + b1) - torch.tanh(b1)) @ W2.T + bias[S] - T

        for _ in range(int(steps)):
            opt.zero_grad()
            loss = torch.mean(misfit() ** 2) + weight_decay * (W1.square().mean() + W2.square().mean())
            loss.backward()
            opt.step()
        with torch.no_grad():
            rms = float(torch.sqrt(torch.mean(misfit() ** 2)))
            rms0 = float(torch.sqrt(torch.mean((T - _segment_means(T, S)) ** 2)))
    finally:
        torch.set_num_threads(threads)
    record = {"samples": int(len(z)), "segments": int(seg.max()) + 1 if seg.size else 0, "hidden": int(hidden),
              "seed": int(seed), "steps": int(steps), "weight_decay": weight_decay,
              "scaled_rms_before": rms0, "scaled_rms_after": rms}
    return ResidualModel(in_scale, out_scale, W1.detach().numpy(), b1.detach().numpy(), W2.detach().numpy(),
                         fit_record=record)


def _segment_means(T, S):
    import torch

    sums = torch.zeros(int(S.max()) + 1, T.shape[1], dtype=T.dtype).index_add_(0, S, T)
    counts = torch.bincount(S, minlength=sums.shape[0]).clamp(min=1).to(T.dtype)[:, None]
    return (sums / counts)[S]


def fit_summary(res: ResidualModel) -> dict[str, Any]:
    return {"hidden": res.hidden, "digest": res.digest, **res.fit_record}
