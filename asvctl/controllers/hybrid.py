"""The ``hybrid`` controller: a model-based base controller and a learned policy in one (docs/hybrid.md).

Two designs, chosen by the policy file:

* **blend** (a plain policy, by default the shipped ``robust``; :class:`BlendController`): the base and
  the policy each compute their thrusts (the base from the estimate, the policy from what it was trained
  on), the thrusters get their weighted sum ``(1 - w) f_b + w f_p``, reallocated to the least total
  thrust that gives the same body force and moment (:func:`asvctl.model.least_thrust`); the share ``w``
  rises where the disturbance estimate wanders as with a wrong model (:class:`Wander`);
* **residual** (a hybrid policy, trained by ``asvctl train --base``; :class:`HybridController`):

Each step the base (by default ``nmpc-offset-free``) computes its thrusts ``f_b`` from the measured
state; the policy sees the usual observation and ``f_b / f_max`` and outputs a correction ``c``;
the thrusters get ``sat(f_b + c)``, and the base is told what was sent (:meth:`Controller.applied`:
its commands in flight and its disturbance estimate then see the real command). The correction is
bounded by the policy's ``scale`` (``|c_i| <= scale * f_max``, set at training).

A hybrid policy is trained by ``asvctl train --base nmpc-offset-free``: the training environment hosts
the same base inside its loop (:class:`asvctl.rl.env.TrackingEnv`), so the policy learns what the
base leaves. Its file records the base spec and the scale; the same file drives this controller.
One step costs the base's step plus the policy's, in either design.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import PolicyError
from ..model import least_thrust, saturate
from .base import ControlContext, Controller
from .policy import SHIPPED, ObservationController, shipped_policy_path

DEFAULT_BASE = "nmpc-offset-free"
DEFAULT_SCALE = 0.5
#: the blend's policy, base, share, gate [N] and share schedule (``blend_high``, ``(wander_low, wander_high)``
#: [N]) when not given: the best trial of ``benchmarks/hybrid_search.py --schedule`` on the selection seed
#: (docs/hybrid.md); the gate and the schedule only where the run has a disturbance estimate ("auto")
DEFAULT_BLEND_POLICY = "robust"
DEFAULT_BLEND_BASE = "nmpc-offset-free:config=hybrid-base"  # the tuned preset, r_l1 0.2074, q_pos 88.69, r_rate 0.114
DEFAULT_SHARE = 0.02233
DEFAULT_GATE = 0.1
DEFAULT_BLEND_HIGH: float | None = 0.5542
DEFAULT_WANDER = (0.70, 0.8829)
#: what the blend's policy sees: what it was trained on (the raw measurements or the estimate), or either
POLICY_INPUTS = ("trained", "estimate", "measurement")
#: the time constants [s] of the disturbance estimate's wander (:class:`Wander`)
WANDER_SLOW_S, WANDER_AVERAGE_S = 2.5, 10.0


def _policy_path(policy) -> Path:
    """The file a hybrid's ``policy`` setting names: None for the shipped hybrid policy, a shipped name, a file."""
    if policy is None:
        return shipped_policy_path("hybrid")
    if str(policy) in (*SHIPPED, "hybrid") and not Path(policy).exists():  # a shipped name
        return shipped_policy_path(str(policy))
    return Path(policy)


def is_residual(policy) -> bool:
    """Whether the policy a hybrid's ``policy`` setting names is a residual hybrid policy (its metadata names a
    base; ``asvctl train --base``) rather than a plain one (the blend); a missing or unreadable file is refused
    here with what is wrong with it."""
    from ..policyfile import load_policy

    return bool(load_policy(_policy_path(policy))[1].get("hybrid"))


def check_base(base) -> None:
    """A hybrid's ``base`` setting: a controller spec that is not itself a hybrid."""
    from ..registry import parse_spec

    if not isinstance(base, str) or not base.strip():
        raise PolicyError(f"hybrid setting base must name a controller spec (e.g. nmpc-offset-free), got {base!r}; "
                          "leave it out for the default")
    if parse_spec(base)[0] == "hybrid":
        raise PolicyError("hybrid setting base cannot be hybrid (a hybrid inside a hybrid); name the controller "
                          "under it, e.g. nmpc-offset-free")


def check_estimate(controller, has_estimate: bool) -> None:
    """Refuse a hybrid whose settings read the estimator's disturbance estimate (``gate``, ``blend_high``) in a
    run without one (``--estimator none``), naming the first such setting."""
    needs = controller.estimate_needs()
    if needs and not has_estimate:
        raise PolicyError(f"hybrid setting {needs[0]} needs the estimator's disturbance estimate; run with "
                          f"--estimator ekf (or ukf), or drop {needs[0]}")


def _gate_factor(gate: float, d) -> float:
    """``min(1, |d| / gate)``, ``d`` the estimator's disturbance force estimate now (its horizontal part)."""
    return min(1.0, math.hypot(float(d[0]), float(d[1])) / gate)


def hybrid_meta(meta: dict, path) -> tuple[str, float]:
    """The base spec and correction scale a hybrid policy's metadata records (refused when it has none)."""
    h = meta.get("hybrid")
    if not isinstance(h, dict) or not isinstance(h.get("base"), str) or not h["base"]:
        raise PolicyError(f"{path} is not a hybrid policy (its metadata names no base controller); train one with "
                          "`asvctl train --base nmpc-offset-free`, or run this policy as drl")
    try:
        scale = float(h.get("scale", DEFAULT_SCALE))
    except (TypeError, ValueError):
        scale = float("nan")
    if not 0 < scale <= 2:
        raise PolicyError(f"{path}: hybrid scale must be in (0, 2], got {h.get('scale')!r}; re-export it with "
                          "`asvctl train`")
    return h["base"], scale


class Wander:
    """How fast the estimator's disturbance estimate wanders: ``sqrt(EMA_10s(|d - EMA_2.5s(d)|^2))`` [N], ``d`` its
    horizontal force estimate.

    A disturbance the model explains (wind, current, the waves of ``paper``) moves the estimate slowly or at the
    wave frequency; a model that is wrong (a thrust lag it lacks, another hull) makes it swing with the
    controller's own motion. Measured on selection seeds (``benchmarks/hybrid_wander.py``, docs/hybrid.md):
    at most 0.69 N under ``paper`` over 30 draws of each trajectory; 5th percentiles of 0.9 N or more on the
    0.4 s lag plant and 1.4 N or more on the river plant (at a share of 0.3; higher at smaller shares); 0 in
    calm water.
    """

    def __init__(self, dt: float):
        self._a, self._b = dt / WANDER_SLOW_S, dt / WANDER_AVERAGE_S
        self._slow: tuple[float, float] | None = None
        self._power = 0.0

    def update(self, disturbance) -> float:
        """The wander after this step's estimate ``disturbance`` (its first two components, [N])."""
        x, y = float(disturbance[0]), float(disturbance[1])  # plain floats: a few microseconds a step less
        if self._slow is None:
            self._slow = (x, y)
        sx, sy = self._slow
        sx += self._a * (x - sx)
        sy += self._a * (y - sy)
        self._slow = (sx, sy)
        self._power += self._b * ((x - sx) ** 2 + (y - sy) ** 2 - self._power)
        return math.sqrt(self._power)


class HybridCore(ObservationController):
    """The hybrid's step around any correction network ``_forward`` (obs -> correction thrusts [N]); the
    ``hybrid`` controller and the training's evaluation share it."""

    name = "hybrid"

    def _setup(self, base_spec: str, scale: float, make) -> None:
        """``make(spec)`` builds the base (:func:`asvctl.controllers.make_controller`, passed in: this module sits
        below the registry)."""
        self.base_spec, self.scale = base_spec, scale
        self.base = make(base_spec)

    def _start_hybrid(self, ctx: ControlContext, cfg) -> None:
        self.base.reset(ctx)
        self._start(ctx, cfg, ctx.params.f_max)

    def act(self, t: float, q: np.ndarray) -> np.ndarray:
        fb = saturate(np.asarray(self.base.act(t, q), dtype=float), self._f_max)
        f = saturate(fb + self._forward(self._observation(t, q, fb / self._f_max)), self._f_max)
        self.base.applied(f)
        self.status = self.base.status
        self._a_prev = f / self._f_max
        return f

    def prepare(self) -> None:
        self.base.prepare()


class HybridController(HybridCore):
    """``hybrid``: the base controller a hybrid policy names, plus that policy's correction."""

    def __init__(self, policy: str | Path | None, base: str | None, make, gate: float = 0.0):
        from ..policyfile import load_policy

        self.path = _policy_path(policy)
        if not self.path.is_file() and self.path == shipped_policy_path("hybrid"):
            raise PolicyError(f"no hybrid policy is shipped at {self.path}; pass hybrid:policy=FILE")
        self.module, self.meta = load_policy(self.path)
        trained_base, scale = hybrid_meta(self.meta, self.path)
        check_base(trained_base if base is None else base)
        self._setup(base or trained_base, scale, make)
        self.trained_base = trained_base
        self.gate = float(gate)

    def reset(self, ctx: ControlContext) -> None:
        import torch

        from ..policyfile import check_meta
        from .policy import fast_network

        super().reset(ctx)
        cfg = check_meta(self.meta, self.path, f_max=ctx.params.f_max, dt=ctx.dt)
        if not cfg.base:
            raise PolicyError(f"{self.path}: its observation has no base thrusts; re-export it with `asvctl train "
                              "--base`")
        self._mlp = fast_network(self.module, cfg.size, torch)
        self._torch = torch
        check_estimate(self, ctx.disturbance is not None)
        self._disturbance = ctx.disturbance
        self._start_hybrid(ctx, cfg)

    def _forward(self, obs: np.ndarray) -> np.ndarray:
        # a network fast_network does not take (an exported .pt2) runs through torch
        c = self._mlp(obs) if self._mlp is not None else self._torch_forward(obs)
        if self.gate > 0:  # the correction where the estimate says there is something to correct
            c = _gate_factor(self.gate, self._disturbance()) * c
        return c

    def estimate_needs(self) -> list[str]:
        """The settings that read the estimator's disturbance estimate."""
        return ["gate"] if self.gate > 0 else []

    def settings(self) -> dict:
        return {"design": "residual", "policy": str(self.path), "base": self.base_spec,
                "trained_base": self.trained_base, "scale": self.scale, "gate": self.gate,
                "base_settings": self.base.settings(),
                "trained": {k: self.meta.get(k) for k in ("algo", "seed", "reward", "scenario", "episodes",
                                                          "estimator")}}


class BlendController(Controller):
    """``hybrid`` with a plain policy: ``least_thrust(sat((1 - w) f_base + w f_policy))``, ``w`` the policy's share.

    Both run as they would alone on the same state (the policy's observation holds its own previous command);
    the base is told the thrust sent (:meth:`Controller.applied`). ``share_high`` and ``wander = (low, high)``
    (N) schedule the share on the situation: it rises linearly from ``share`` to ``share_high`` as the
    disturbance estimate's :class:`Wander` goes from ``low`` to ``high`` (the policy where the model looks
    wrong). ``gate`` (N) then scales the share by ``min(1, |d| / gate)``, ``d`` the estimator's horizontal
    disturbance estimate: the base's command alone (reallocated) where there is nothing to reject. ``auto``
    names the settings left at their default, kept only where the run has a disturbance estimate;
    ``policy_input`` what the policy sees (:data:`POLICY_INPUTS`). The reallocation needs a model whose
    thrusters are linear (no reverse loss, no dead band); on another model the sum is sent as it is.
    """

    name = "hybrid"

    def __init__(self, policy, base: str, share: float, make, gate: float = 0.0, share_high: float | None = None,
                 wander: tuple[float, float] = DEFAULT_WANDER, auto=(), policy_input: str = "trained",
                 wander_given=()):
        check_base(base)
        self.policy = make("drl", policy=policy)  # None: the shipped default policy
        self.base_spec, self.share, self.gate = base, float(share), float(gate)
        self.share_high = None if share_high is None else float(share_high)
        self.wander = (float(wander[0]), float(wander[1]))
        #: the settings ("gate", "blend_high") left at "auto": on with a disturbance estimate, off without one
        self.auto = tuple(k for k in auto if (k == "gate" and self.gate > 0) or (k == "blend_high" and
                                                                                 self.share_high is not None))
        if policy_input not in POLICY_INPUTS:
            raise PolicyError(f"hybrid setting policy_input must be one of {', '.join(POLICY_INPUTS)}, got "
                              f"{policy_input!r}")
        self.policy_input = policy_input
        #: the wander bounds given explicitly (they read the estimate as the schedule does)
        self.wander_given = tuple(k for k in wander_given if self.share_high is not None)
        if self.share_high is not None and not 0 <= self.wander[0] < self.wander[1]:
            unset = [k for k in ("wander_low", "wander_high") if k not in self.wander_given]
            hint = (f" ({unset[0]} is its default; give both)" if len(unset) == 1 else "")
            raise PolicyError(f"hybrid settings wander_low and wander_high must satisfy 0 <= wander_low < "
                              f"wander_high, got {self.wander[0]:g} and {self.wander[1]:g}{hint}")
        self.base = make(base)
        self.path, self.meta = self.policy.path, self.policy.meta  # the trained-estimator check reads them

    def reset(self, ctx: ControlContext) -> None:
        super().reset(ctx)
        check_estimate(self, ctx.disturbance is not None)
        estimated = ctx.disturbance is not None  # the settings left at "auto" only where there is an estimate
        self._gate = self.gate if estimated or "gate" not in self.auto else 0.0
        scheduled = self.share_high is not None and (estimated or "blend_high" not in self.auto)
        self._wander = Wander(ctx.dt) if scheduled else None
        if self.policy_input == "measurement" and ctx.measurement is None:
            raise PolicyError("hybrid setting policy_input=measurement needs the loop's raw measurement, which "
                              "this loop does not offer; use policy_input=estimate")
        self.base.reset(ctx)
        self.policy.reset(ctx)
        self._raw = self._policy_raw(ctx.measurement is not None)
        #: what the last run used: the "auto" settings resolved, and what the policy saw
        self._in_effect = {"gate": self._gate, "blend_high": self.share_high if self._wander is not None else None,
                           "policy_sees": "raw measurements" if self._raw else "estimate"}
        p = ctx.params
        self._p, self._f_max = p, p.f_max
        self._reallocate = p.reverse_efficiency == 1.0 and p.dead_band == 0.0

    def act(self, t: float, q: np.ndarray) -> np.ndarray:
        fb = np.asarray(self.base.act(t, q), dtype=float)
        fp = np.asarray(self.policy.act(t, self.ctx.measurement() if self._raw else q), dtype=float)
        w = self.share
        d = self.ctx.disturbance() if self._wander is not None or self._gate > 0 else None  # once a step
        if self._wander is not None:  # more of the policy where the estimate wanders as with a wrong model
            lo, hi = self.wander
            s = min(1.0, max(0.0, (self._wander.update(d) - lo) / (hi - lo)))
            w += (self.share_high - w) * s
        if self._gate > 0:
            w *= _gate_factor(self._gate, d)
        f = saturate((1.0 - w) * fb + w * fp, self._f_max)
        if self._reallocate:
            f = least_thrust(f, self._p)
        self.base.applied(f)
        self.status = self.base.status
        return f

    def prepare(self) -> None:
        self.base.prepare()

    def _policy_raw(self, offered: bool) -> bool:
        """Whether the policy gets the raw measurement rather than the estimate (``policy_input``; "trained":
        the raw measurement for a policy trained on it, where the loop offers it)."""
        if self.policy_input == "trained":
            return offered and (self.meta.get("estimator") or "none") == "none"
        return self.policy_input == "measurement"

    def policy_estimator(self, estimator: str) -> str:
        """What the policy sees in a run behind ``estimator``: ``"none"`` (the raw measurements) or its name."""
        return "none" if self._policy_raw(True) else estimator

    def estimate_needs(self) -> list[str]:
        """The settings given that read the estimator's disturbance estimate (not those left at "auto")."""
        return [k for k, on in (("gate", self.gate > 0), ("blend_high", self.share_high is not None))
                if on and k not in self.auto] + list(self.wander_given)

    def estimate_drops(self) -> list[str]:
        """The settings left at "auto" that a run without a disturbance estimate turns off."""
        return list(self.auto)

    def settings(self) -> dict:
        return {"design": "blend", "policy": str(self.path), "base": self.base_spec, "blend": self.share,
                "gate": self.gate, "blend_high": self.share_high,
                "wander": list(self.wander) if self.share_high is not None else None, "auto": list(self.auto),
                "policy_input": self.policy_input, "in_effect": getattr(self, "_in_effect", None),
                "base_settings": self.base.settings(), "policy_settings": self.policy.settings()}
