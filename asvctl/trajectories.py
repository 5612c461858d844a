"""Reference trajectories with analytic derivatives (SPEC §5).

Every family defines its path ``p(t)`` and its first and second time
derivatives in closed form; the reference state follows from them:
``psi_d = atan2(y', x')`` (path tangent), ``u_d = |p'|`` (path speed),
``v_d = 0`` and ``r_d = (x' y'' - y' x'') / |p'|^2`` (curvature times speed).

Defaults (all lengths in m, speeds in m/s, angles in rad, durations in s):

============== ================================================================ ========
family         parameters (defaults)                                            duration
============== ================================================================ ========
sinusoid       amplitude 1.0, wavelength 8.0, speed 0.2 (along the axis),        60
               direction 0.0, x0 0, y0 0
c-curve        radius 3.0, speed 0.2, turn +1 (towards +y) / -1, direction 0.0   47.1 (a half circle)
line           speed 0.2, direction 0.0                                          60
random-sinusoid amplitude U[0.5, 1.5], wavelength U[6, 12], speed U[0.15, 0.3],  60 (training episodes: 30)
               direction U[-pi, pi) drawn from the seed
============== ================================================================ ========
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np

from .errors import InputError


@dataclass(frozen=True)
class Trajectory:
    """Base class: subclasses implement :meth:`path`."""

    family: ClassVar[str] = ""
    x0: float = 0.0
    y0: float = 0.0
    direction: float = 0.0

    def local_path(self, t: np.ndarray):
        """Path in the trajectory's own frame: ``(px, py, dpx, dpy, ddpx, ddpy)`` arrays."""
        raise NotImplementedError

    @property
    def default_duration(self) -> float:
        return 60.0

    def path(self, t):
        """Inertial position, velocity and acceleration, each a pair of arrays."""
        px, py, dx, dy, ddx, ddy = self.local_path(np.asarray(t, dtype=float))
        c, s = math.cos(self.direction), math.sin(self.direction)
        rot = lambda a, b: (c * a - s * b, s * a + c * b)  # noqa: E731
        p = rot(px, py)
        return (p[0] + self.x0, p[1] + self.y0), rot(dx, dy), rot(ddx, ddy)

    def __call__(self, t) -> np.ndarray:
        """Reference state ``q_d = [x_d, y_d, psi_d, u_d, v_d, r_d]``, shape ``t.shape + (6,)``."""
        (x, y), (dx, dy), (ddx, ddy) = self.path(t)
        speed2 = dx * dx + dy * dy
        if np.ndim(x) == 0:  # one time: skip the array machinery (controllers call this every step)
            return np.array([x, y, math.atan2(dy, dx), math.sqrt(speed2), 0.0, (dx * ddy - dy * ddx) / speed2])
        out = np.stack(np.broadcast_arrays(
            x, y, np.arctan2(dy, dx), np.sqrt(speed2), np.zeros_like(x), (dx * ddy - dy * ddx) / speed2), axis=-1)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"family": self.family, **asdict(self)}


@dataclass(frozen=True)
class Sinusoid(Trajectory):
    """``p(t) = [U t, A sin(2 pi U t / lambda)]`` rotated by ``direction`` and shifted to (x0, y0)."""

    family: ClassVar[str] = "sinusoid"
    amplitude: float = 1.0
    wavelength: float = 8.0
    speed: float = 0.2

    def local_path(self, t):
        k = 2 * math.pi / self.wavelength
        s = self.speed * t
        sin, cos = np.sin(k * s), np.cos(k * s)
        a, u = self.amplitude, self.speed
        return s, a * sin, np.full_like(s, u), a * k * u * cos, np.zeros_like(s), -a * k * k * u * u * sin


@dataclass(frozen=True)
class CCurve(Trajectory):
    """Circular arc of ``radius`` at constant ``speed``, starting at (x0, y0) heading ``direction``."""

    family: ClassVar[str] = "c-curve"
    radius: float = 3.0
    speed: float = 0.2
    turn: float = 1.0

    @property
    def default_duration(self) -> float:
        return math.pi * self.radius / self.speed

    def local_path(self, t):
        w = self.speed / self.radius
        sin, cos = np.sin(w * t), np.cos(w * t)
        R, U, s = self.radius, self.speed, math.copysign(1.0, self.turn)
        return R * sin, s * R * (1 - cos), U * cos, s * U * sin, -U * w * sin, s * U * w * cos


@dataclass(frozen=True)
class Line(Trajectory):
    """Straight line at constant ``speed``."""

    family: ClassVar[str] = "line"
    speed: float = 0.2

    def local_path(self, t):
        z = np.zeros_like(t)
        return self.speed * t, z, z + self.speed, z, z, z


def random_sinusoid(rng: np.random.Generator, x0: float = 0.0, y0: float = 0.0) -> Sinusoid:
    """A training sinusoid with random amplitude, wavelength, speed and direction."""
    return Sinusoid(x0=x0, y0=y0, direction=float(rng.uniform(-math.pi, math.pi)),
                    amplitude=float(rng.uniform(0.5, 1.5)), wavelength=float(rng.uniform(6.0, 12.0)),
                    speed=float(rng.uniform(0.15, 0.3)))


FAMILIES: dict[str, type[Trajectory]] = {"sinusoid": Sinusoid, "c-curve": CCurve, "line": Line}
TRAJECTORY_NAMES = (*FAMILIES, "random-sinusoid")


def make_trajectory(name: str, seed: int = 0, **params: float) -> Trajectory:
    """A trajectory by family name; ``random-sinusoid`` draws its parameters from ``seed``."""
    if name == "random-sinusoid":
        return random_sinusoid(np.random.default_rng(np.random.SeedSequence([seed, 0x7A])))
    if name not in FAMILIES:
        raise InputError(f"unknown trajectory '{name}'; use one of {', '.join(TRAJECTORY_NAMES)}")
    try:
        return FAMILIES[name](**params)
    except TypeError as exc:
        raise InputError(f"bad parameters for trajectory '{name}': {exc}") from None


def trajectory_from_dict(d: dict[str, Any]) -> Trajectory:
    """Inverse of :meth:`Trajectory.to_dict`."""
    d = dict(d)
    family = d.pop("family", None)
    if family not in FAMILIES:
        raise InputError(f"unknown trajectory family {family!r}; use one of {', '.join(FAMILIES)}")
    return FAMILIES[family](**d)
