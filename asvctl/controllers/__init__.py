"""Controllers behind one interface (:class:`Controller`), built by name with :func:`make_controller`.

The names live in :data:`CONTROLLERS` (an :class:`asvctl.registry.Registry`): the built-ins
below, any installed package's ``asvctl.controllers`` entry points, and ``package.module:Class``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..errors import InputError
from ..registry import Registry, subclass_entry
from .base import ControlContext, Controller


CONTROLLERS = Registry("controller", "asvctl.controllers",
                       subclass_entry(Controller, "controller", "asvctl.controllers.Controller"))


def make_controller(spec: str, **options) -> Controller:
    """A controller by name or spec (``"pid"``, ``"pid:kp=[1,1,2]"``, ``"pkg.mod:Class"``).

    ``options`` are the fields of its settings dataclass, e.g. ``make_controller("pid", kp=(1, 1, 2))``
    or ``make_controller("nmpc", horizon=20)``; ``settings=`` passes a whole settings object.
    (``compare`` labels a controller given by name with the spec as written.)
    """
    ctrl = CONTROLLERS.make(spec, **options)
    if not isinstance(ctrl, Controller):
        raise InputError(f"controller '{spec}' built a {type(ctrl).__name__}, not an asvctl Controller")
    return ctrl


def controller_names() -> list[str]:
    return CONTROLLERS.names()


# -- the built-ins: lazy imports, so naming one does not import the others (CasADi, torch) --

def _pid(settings):
    from .pid import PIDController

    return PIDController(settings)


def _excitation(settings):
    from .excitation import ExcitationController

    return ExcitationController(settings)


def _nmpc(offset_free: bool):
    def factory(settings):
        from .nmpc import NMPCController

        return NMPCController(dataclasses.replace(settings, offset_free=offset_free))
    return factory


@dataclass(frozen=True)
class PolicySettings:
    """Settings of the ``drl`` controller.

    policy : the TorchScript policy file (None: the shipped default)
    action_filter : weight of the previous command in a first-order filter on the network's thrusts,
        in [0, 1) (``drl:action_filter=0.3``); 0: none (training has no filter, so none by default)
    """

    policy: str | None = None
    action_filter: float = 0.0


def _policy_setting(kind: str, policy) -> None:
    """A ``policy`` setting is a path or a shipped name (a number from a spec, ``drl:policy=1``, is refused)."""
    import os

    if policy is not None and not (isinstance(policy, os.PathLike) or (isinstance(policy, str) and policy.strip())):
        from ..errors import PolicyError

        raise PolicyError(f"{kind} setting policy must be a policy file or a shipped name (default, robust, ...), "
                          f"got {policy!r}")


def _drl(settings: PolicySettings):
    from .policy import PolicyController

    _policy_setting("drl", settings.policy)
    return PolicyController(settings.policy, action_filter=settings.action_filter)


@dataclass(frozen=True)
class HybridSettings:
    """Settings of the ``hybrid`` controller (docs/hybrid.md); the policy file picks the design.

    policy : a plain policy (``asvctl train``; the blend design) or a hybrid policy (``asvctl train --base``;
        the residual design); None: the blend with the shipped ``robust`` policy (``hybrid:policy=hybrid``: the
        shipped residual policy)
    base : the base controller spec (residual: None for the one the policy was trained with; blend: None for
        ``nmpc-offset-free:config=hybrid-base``, the tuned preset with ``r_l1``, ``q_pos`` and ``r_rate`` from
        the search of the blend on selection seeds)
    blend : the policy's share ``w`` in [0, 1] of the blend's command ``(1 - w) f_base + w f_policy`` (None:
        the searched 0.02233); only with a plain policy
    gate : [N] the correction (residual) or the policy's share (blend) is scaled by ``min(1, |d| / gate)``,
        ``d`` the estimator's horizontal disturbance force estimate: the base alone where there is nothing
        to correct (calm water), all of it under disturbances (0: no gate; ``"auto"``, the default: the
        blend's default gate of 0.1 N when the run has a disturbance estimate, none without one or in the residual;
        docs/hybrid.md)
    blend_high : the blend's share where the model looks wrong (None: no schedule, the share is ``blend``); the
        share rises linearly from ``blend`` to ``blend_high`` as the wander of the estimator's disturbance
        estimate (:class:`asvctl.controllers.hybrid.Wander`) goes from ``wander_low`` to ``wander_high`` [N]
        (``"auto"``, the default: the blend's default schedule, 0.5542 from 0.70 to 0.8829 N, when the run has a
        disturbance estimate; the wander bounds default to those too)
    policy_input : what the blend's policy sees: ``trained`` (the default: the raw measurements for a policy
        trained on them, the estimate for one trained behind an estimator), ``estimate`` or ``measurement``
    """

    policy: str | None = None
    base: str | None = None
    blend: float | None = None
    gate: float | str = "auto"
    blend_high: float | str | None = "auto"
    wander_low: float | None = None
    wander_high: float | None = None
    policy_input: str = "trained"


def _hybrid(settings: HybridSettings):
    from .. import checks
    from . import hybrid as h

    def auto_or(key: str, value, check):  # "auto": the default, kept only where the run has an estimate
        if value == "auto":
            return None
        if isinstance(value, str):
            words = "a number, auto or null" if key == "blend_high" else "a number or auto"
            raise PolicyError(f"hybrid setting {key} must be {words}, got {value!r}")
        return check(value)

    def number(key: str, high: float):
        return lambda v: checks.number(f"hybrid setting {key}", v, low=0.0, high=high)

    from ..errors import PolicyError

    gate = auto_or("gate", settings.gate, number("gate", 1e3))
    _policy_setting("hybrid", settings.policy)
    if settings.policy is None or not h.is_residual(settings.policy):
        share = h.DEFAULT_SHARE if settings.blend is None else number("blend", 1.0)(settings.blend)
        base = h.DEFAULT_BLEND_BASE if settings.base is None else settings.base
        high = auto_or("blend_high", settings.blend_high, lambda v: None if v is None else number("blend_high", 1.0)(v))
        given = {k: number(k, 1e3)(getattr(settings, k)) for k in ("wander_low", "wander_high")
                 if getattr(settings, k) is not None}  # the wander bounds given; the others default
        wander = (given.get("wander_low", h.DEFAULT_WANDER[0]), given.get("wander_high", h.DEFAULT_WANDER[1]))
        if high is None and settings.blend_high != "auto" and given:
            raise PolicyError("hybrid settings wander_low and wander_high shape the share's schedule, which "
                              "blend_high=null turns off; drop them, or give blend_high")
        auto = [k for k in ("gate", "blend_high") if getattr(settings, k) == "auto"]
        return h.BlendController(settings.policy or h.DEFAULT_BLEND_POLICY, base, share, make_controller,
                                 h.DEFAULT_GATE if gate is None else gate,
                                 share_high=h.DEFAULT_BLEND_HIGH if "blend_high" in auto else high, wander=wander,
                                 auto=auto, policy_input=settings.policy_input, wander_given=list(given))
    given = [k for k, unset in (("blend", None), ("blend_high", "auto"), ("wander_low", None), ("wander_high", None),
                                ("policy_input", "trained")) if getattr(settings, k) != unset]
    if given:  # the blend's settings, on a residual policy
        raise PolicyError(f"hybrid setting {given[0]} applies to a plain policy (asvctl train); this one is a residual "
                          f"hybrid policy (asvctl train --base): drop {given[0]}, or pass a plain policy")
    return h.HybridController(settings.policy, settings.base, make_controller, gate=gate or 0.0)


def _register_builtins() -> None:
    from .excitation import ExcitationSettings
    from .nmpc import NMPCSettings
    from .pid import PIDGains

    CONTROLLERS.register("pid", _pid, PIDGains, "model-based PI position/velocity controller (the simple baseline)")
    CONTROLLERS.register("excitation", _excitation, ExcitationSettings, "multisine/PRBS thrusts for identification")
    CONTROLLERS.register("nmpc", _nmpc(False), NMPCSettings, "nonlinear MPC (CasADi, RTI)")
    CONTROLLERS.register("nmpc-offset-free", _nmpc(True), NMPCSettings, "NMPC with a disturbance estimate")
    CONTROLLERS.register("drl", _drl, PolicySettings, "a TorchScript policy written by asvctl train")
    CONTROLLERS.register("hybrid", _hybrid, HybridSettings, "the offset-free NMPC and a learned policy in one: "
                         "a blend of their thrusts (a plain policy) or a learned correction (asvctl train --base)")


_register_builtins()
CONTROLLER_NAMES = tuple(CONTROLLERS.names())

__all__ = ["CONTROLLERS", "CONTROLLER_NAMES", "ControlContext", "Controller", "HybridSettings", "PolicySettings", "controller_names",
           "make_controller"]
