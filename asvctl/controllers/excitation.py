"""Seeded excitation signals for identification experiments.

``multisine``: per thruster, a sum of sines at log-spaced frequencies in
[f_low, f_high] Hz with random phases (different per thruster, so surge, sway
and yaw are excited independently), scaled to ``level * f_max`` peak.
``prbs``: per thruster, a random ±``level * f_max`` level held for a random
number of control steps between ``min_hold`` and ``max_hold``.
``multilevel``: like ``prbs``, but each new level is drawn uniformly from ``[-level, level] * f_max``:
steps (a thrust lag shows as the rise after each, a pure delay as a shift: the two separate, which a
multisine below 0.5 Hz cannot do), every amplitude (linear and quadratic drag separate over the speeds
reached) and small commands (a dead band shows); the signal docs/identification.md recommends.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError
from .base import ControlContext, Controller


SIGNALS = ("multisine", "prbs", "multilevel")


@dataclass(frozen=True)
class ExcitationSettings:
    signal: str = "multisine"
    level: float = 0.8  # fraction of f_max at the peak
    f_low: float = 0.005  # Hz
    f_high: float = 0.5  # Hz
    components: int = 16
    min_hold: int = 5  # steps (prbs)
    max_hold: int = 40

    def __post_init__(self):
        from .. import checks

        if self.signal not in SIGNALS:
            raise InputError(f"unknown excitation signal '{self.signal}'; use {', '.join(SIGNALS)}")
        checks.number("excitation setting level", self.level, low=0.0, low_open=True, high=1.0)
        checks.number("excitation setting f_low", self.f_low, low=0.0, low_open=True, high=5.0, unit="Hz")
        checks.number("excitation setting f_high", self.f_high, low=0.0, low_open=True, high=5.0, unit="Hz")
        if self.f_high <= self.f_low:
            raise InputError(f"excitation setting f_high ({self.f_high:g} Hz) must be above f_low "
                             f"({self.f_low:g} Hz)")
        checks.integer("excitation setting components", self.components, low=1, high=1000)
        checks.integer("excitation setting min_hold", self.min_hold, low=1, high=10 ** 6)
        checks.integer("excitation setting max_hold", self.max_hold, low=self.min_hold, high=10 ** 6)


class ExcitationController(Controller):
    name = "excitation"
    tracks_reference = False  # it drives the thrusters for identification; the trajectory only sets the start

    def __init__(self, settings: ExcitationSettings | None = None):
        self.s = settings or ExcitationSettings()
        if self.s.signal not in SIGNALS:
            raise InputError(f"unknown excitation signal '{self.s.signal}'; use {', '.join(SIGNALS)}")

    def reset(self, ctx: ControlContext) -> None:
        super().reset(ctx)
        rng = np.random.default_rng(np.random.SeedSequence([ctx.seed, 0xE1]))
        s = self.s
        self._freqs = 2 * np.pi * np.geomspace(s.f_low, s.f_high, s.components)
        self._phase = rng.uniform(0, 2 * np.pi, (4, s.components))
        # normalise each channel to its peak over a long grid (so the level is a true bound)
        grid = np.arange(0, 1.0 / s.f_low, 0.05)
        peaks = np.abs(np.sin(grid[:, None, None] * self._freqs + self._phase).sum(-1)).max(0)
        self._gain = s.level * ctx.params.f_max / peaks
        self._rng = rng
        self._peak = s.level * ctx.params.f_max
        self._level = (rng.choice([-1.0, 1.0], 4) if s.signal != "multilevel" else rng.uniform(-1, 1, 4)) * self._peak
        self._hold = rng.integers(s.min_hold, s.max_hold + 1, 4)

    def act(self, t: float, q: np.ndarray) -> np.ndarray:
        if self.s.signal == "multisine":
            return self._gain * np.sin(t * self._freqs + self._phase).sum(-1)
        self._hold -= 1
        flip = self._hold <= 0
        if flip.any():
            if self.s.signal == "multilevel":
                self._level[flip] = self._rng.uniform(-1.0, 1.0, int(flip.sum())) * self._peak
            else:
                self._level[flip] *= -1
            self._hold[flip] = self._rng.integers(self.s.min_hold, self.s.max_hold + 1, int(flip.sum()))
        return self._level.copy()

    def settings(self) -> dict:
        return asdict(self.s)
