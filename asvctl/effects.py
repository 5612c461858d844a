"""Plant effects: what each one needs and which simulator backends implement it (docs/simulator.md).

The plant (:class:`asvctl.model.VesselParams`) carries the built-in effects as fields — thrust lag,
quadratic drag, dead band, reverse efficiency, actuation and measurement delay — and any number of
*plug-in* effects as specs (``effects: ["pkg.mod:Gust:force=0.5"]`` in a vessel file). Each effect
declares where it acts, the state and random draws it keeps, and the backends that implement it;
the simulator (:class:`asvctl.sim.Simulator`) picks a backend that implements every active effect:
``backend="compiled"`` refuses a plant with an effect the compiled step lacks (naming it), and
``auto`` falls back to NumPy and says why (``Simulator.backend_reason``, recorded in every log's
metadata). Nothing is ever skipped silently.

A plug-in effect is a :class:`PlantEffect` subclass in the user's own file, named by
``path/to/file.py:Class`` or ``package.module:Class`` (settings as ``NAME:key=value``), or
registered once through the entry-point group ``asvctl.effects``. Two stages:

* ``actuate(f)``: the thrusts ``(n, 4)`` the thrusters deliver from the command (after the built-in
  actuator effects, before the thrust lag and the dynamics);
* ``force(q, f)``: a body-frame force/moment ``(3, n)`` on vessels in states ``q (6, n)``, held over
  the control step like the wind and the waves: a disturbance process of one's own. Its random draws
  come from the generator ``reset(rng, n, dt)`` hands it (its own stream: the scenario's processes
  draw what they drew before).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .registry import Registry, subclass_entry

#: the simulator backends (:class:`asvctl.sim.Simulator`)
BACKENDS = ("float", "numpy", "compiled")


@dataclass(frozen=True)
class BuiltinEffect:
    """A built-in effect: the :class:`~asvctl.model.VesselParams` fields it reads, where it acts, who implements it.

    ``state`` names what the simulator keeps for it between steps (the lag's delivered thrust, the
    delay lines); ``backends`` the simulator backends that implement it.
    """

    name: str
    fields: tuple[str, ...]
    stage: str
    backends: frozenset[str]
    state: str = ""

    def active(self, p) -> bool:
        return any(getattr(p, f) != p.EFFECTS[f] for f in self.fields)


#: the built-in effects, in the order they act; the delays and the actuator nonlinearity are applied
#: around every backend's step (so the compiled step has them), the lag and the quadratic drag inside
#: the NumPy step only
BUILTIN = (
    BuiltinEffect("actuation_delay", ("actuation_delay",), "actuator", frozenset({"numpy", "compiled"}),
                  "the last actuation_delay commands"),
    BuiltinEffect("dead_band", ("dead_band",), "actuator", frozenset({"numpy", "compiled"})),
    BuiltinEffect("reverse_efficiency", ("reverse_efficiency",), "actuator", frozenset({"numpy", "compiled"})),
    BuiltinEffect("thrust_lag", ("thrust_lag",), "actuator", frozenset({"numpy"}), "the delivered thrust"),
    BuiltinEffect("quadratic_drag", ("dq11", "dq22", "dq33"), "dynamics", frozenset({"numpy"})),
    BuiltinEffect("residual", ("residual",), "dynamics", frozenset({"numpy"})),
    BuiltinEffect("measurement_delay", ("measurement_delay",), "measurement", frozenset({"numpy", "compiled"}),
                  "the last measurement_delay states"),
)


class PlantEffect:
    """Base class of a plug-in plant effect (see the module). Subclasses override what they use.

    ``backends`` lists the simulator backends that implement it: a plug-in runs in the NumPy step.
    ``Settings`` (a dataclass, optional) holds its options; the constructor gets an instance.
    """

    name = "effect"
    backends: frozenset[str] = frozenset({"numpy"})

    def __init__(self, settings=None):
        self.settings = settings

    def reset(self, rng: np.random.Generator, n: int, dt: float) -> None:
        """At the start of a run: the effect's own generator, the number of vessels, the control period."""

    def actuate(self, f: np.ndarray) -> np.ndarray:
        """Delivered thrusts ``(n, 4)`` from the commanded ones (identity unless overridden)."""
        return f

    def force(self, q: np.ndarray, f: np.ndarray) -> np.ndarray | None:
        """A body-frame force/moment ``(3, n)`` on vessels in states ``q (6, n)`` (None: none)."""
        return None

    @classmethod
    def acts_on_force(cls) -> bool:
        return cls.force is not PlantEffect.force

    @classmethod
    def acts_on_thrust(cls) -> bool:
        return cls.actuate is not PlantEffect.actuate


#: plug-in plant effects by name (entry-point group ``asvctl.effects``; ``module:Class`` on the spot)
EFFECTS = Registry("plant effect", "asvctl.effects",
                   subclass_entry(PlantEffect, "plant effect", "asvctl.effects.PlantEffect"))


def make_effects(specs) -> list[PlantEffect]:
    """The plug-in effects the specs name (a vessel's ``effects``), each a fresh object."""
    out = []
    for spec in specs:
        effect = EFFECTS.make(spec)
        if not isinstance(effect, PlantEffect):
            raise InputError(f"plant effect '{spec}' built a {type(effect).__name__}, not an asvctl PlantEffect")
        out.append(effect)
    return out


def active(p, plugins: list[PlantEffect] = ()) -> list[tuple[str, frozenset[str]]]:
    """``(name, backends)`` of every effect the plant ``p`` has switched on, built-ins first."""
    found = [(e.name, e.backends) for e in BUILTIN if e.active(p)]
    return found + [(getattr(e, "name", type(e).__name__), frozenset(e.backends)) for e in plugins]


def unsupported(p, backend: str, plugins: list[PlantEffect] = ()) -> list[str]:
    """The active effects of ``p`` that ``backend`` does not implement."""
    return [name for name, backends in active(p, plugins) if backend not in backends]
