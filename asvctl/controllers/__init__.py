"""Controllers behind one interface (:class:`Controller`), built by name with :func:`make_controller`."""

from __future__ import annotations

from ..errors import InputError
from .base import ControlContext, Controller

CONTROLLER_NAMES = ("pid", "excitation", "nmpc", "nmpc-offset-free", "drl")


def make_controller(name: str, **options) -> Controller:
    """A controller by name; ``options`` go to its constructor."""
    if name == "pid":
        from .pid import PIDController

        return PIDController(**options)
    if name == "excitation":
        from .excitation import ExcitationController, ExcitationSettings

        return ExcitationController(ExcitationSettings(**options) if options else None)
    if name == "drl":
        from .policy import PolicyController

        return PolicyController(**options)
    if name in ("nmpc", "nmpc-offset-free"):
        from dataclasses import replace

        from .nmpc import NMPCController, NMPCSettings

        settings = options.pop("settings", None) or NMPCSettings()
        settings = replace(settings, offset_free=name == "nmpc-offset-free", **options)  # validated in __post_init__
        return NMPCController(settings)
    raise InputError(f"unknown controller '{name}'; use one of {', '.join(CONTROLLER_NAMES)}")


__all__ = ["CONTROLLER_NAMES", "ControlContext", "Controller", "make_controller"]
