"""Reference trajectories with analytic derivatives (docs/conventions.md).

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
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .errors import InputError

if TYPE_CHECKING:  # the registry imports this module: the name for annotations only
    from .registry import Entry


@dataclass(frozen=True)
class Trajectory:
    """Base class: subclasses implement :meth:`local_path`."""

    family: ClassVar[str] = ""
    #: ``local_path(t, ops)`` also takes ``ops=math`` for one float time (the built-in families); a
    #: plug-in that implements ``local_path(t)`` for arrays only leaves this False
    scalar_ops: ClassVar[bool] = False
    x0: float = 0.0
    y0: float = 0.0
    direction: float = 0.0

    def local_path(self, t: np.ndarray, ops=np):
        """Path in the trajectory's own frame: ``(px, py, dpx, dpy, ddpx, ddpy)``, arrays or scalars (the
        caller broadcasts them); ``ops`` is ``numpy``, or ``math`` for one float time when :attr:`scalar_ops`."""
        raise NotImplementedError

    @property
    def default_duration(self) -> float:
        return 60.0

    def path(self, t):
        """Inertial position, velocity and acceleration, each a pair; floats for a float ``t`` when
        :attr:`scalar_ops`, else arrays or, where a family's term does not depend on ``t``, scalars
        (broadcast them to ``t``'s shape, as :meth:`__call__` does)."""
        if self.scalar_ops and isinstance(t, (float, int)):
            px, py, dx, dy, ddx, ddy = self.local_path(float(t), math)
        else:
            px, py, dx, dy, ddx, ddy = self.local_path(np.asarray(t, dtype=float))
        c, s = math.cos(self.direction), math.sin(self.direction)
        rot = lambda a, b: (c * a - s * b, s * a + c * b)  # noqa: E731
        p = rot(px, py)
        return (p[0] + self.x0, p[1] + self.y0), rot(dx, dy), rot(ddx, ddy)

    def __call__(self, t) -> np.ndarray:
        """Reference state ``q_d = [x_d, y_d, psi_d, u_d, v_d, r_d]``, shape ``t.shape + (6,)``."""
        (x, y), (dx, dy), (ddx, ddy) = self.path(t)
        speed2 = dx * dx + dy * dy
        if np.ndim(t) == 0:  # one time: skip the array machinery (controllers call this every step)
            return np.array([x, y, math.atan2(dy, dx), math.sqrt(speed2), 0.0, (dx * ddy - dy * ddx) / speed2])
        t = np.asarray(t, dtype=float)  # families return scalars for what does not depend on t
        out = np.empty(t.shape + (6,))
        out[..., 0], out[..., 1], out[..., 2] = x, y, np.arctan2(dy, dx)
        out[..., 3], out[..., 4], out[..., 5] = np.sqrt(speed2), 0.0, (dx * ddy - dy * ddx) / speed2
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"family": self.family, **asdict(self)}


@dataclass(frozen=True)
class Sinusoid(Trajectory):
    """``p(t) = [U t, A sin(2 pi U t / lambda)]`` rotated by ``direction`` and shifted to (x0, y0)."""

    family: ClassVar[str] = "sinusoid"
    scalar_ops: ClassVar[bool] = True
    amplitude: float = 1.0
    wavelength: float = 8.0
    speed: float = 0.2

    def local_path(self, t, ops=np):
        k = 2 * math.pi / self.wavelength
        s = self.speed * t
        sin, cos = ops.sin(k * s), ops.cos(k * s)
        a, u = self.amplitude, self.speed
        return s, a * sin, u, a * k * u * cos, 0.0, -a * k * k * u * u * sin


@dataclass(frozen=True)
class CCurve(Trajectory):
    """Circular arc of ``radius`` at constant ``speed``, starting at (x0, y0) heading ``direction``."""

    family: ClassVar[str] = "c-curve"
    scalar_ops: ClassVar[bool] = True
    radius: float = 3.0
    speed: float = 0.2
    turn: float = 1.0

    @property
    def default_duration(self) -> float:
        return math.pi * self.radius / self.speed

    def local_path(self, t, ops=np):
        w = self.speed / self.radius
        sin, cos = ops.sin(w * t), ops.cos(w * t)
        R, U, s = self.radius, self.speed, math.copysign(1.0, self.turn)
        return R * sin, s * R * (1 - cos), U * cos, s * U * sin, -U * w * sin, s * U * w * cos


@dataclass(frozen=True)
class Line(Trajectory):
    """Straight line at constant ``speed``."""

    family: ClassVar[str] = "line"
    scalar_ops: ClassVar[bool] = True
    speed: float = 0.2

    def local_path(self, t, ops=np):
        return self.speed * t, 0.0, self.speed, 0.0, 0.0, 0.0


def random_sinusoid(rng: np.random.Generator, x0: float = 0.0, y0: float = 0.0) -> Sinusoid:
    """A training sinusoid with random amplitude, wavelength, speed and direction."""
    return Sinusoid(x0=x0, y0=y0, direction=float(rng.uniform(-math.pi, math.pi)),
                    amplitude=float(rng.uniform(0.5, 1.5)), wavelength=float(rng.uniform(6.0, 12.0)),
                    speed=float(rng.uniform(0.15, 0.3)))


@dataclass(frozen=True)
class RandomSinusoid:
    """Settings of ``random-sinusoid``: the seed of the draw (the run's seed unless given)."""

    seed: int = 0


def _draw_sinusoid(settings: RandomSinusoid) -> Sinusoid:
    from . import checks

    checks.seed(settings.seed, "random-sinusoid setting seed")
    return random_sinusoid(np.random.default_rng(np.random.SeedSequence([settings.seed, 0x7A])))


def _entry_from_object(name: str, obj: Any) -> Entry:
    from .registry import Entry

    if not (isinstance(obj, type) and issubclass(obj, Trajectory)):
        raise InputError(f"trajectory '{name}' is {obj!r}, not a subclass of asvctl.trajectories.Trajectory")
    return Entry(name, lambda settings: settings, obj)  # a Trajectory dataclass is its own settings


def _registry():
    from .registry import Registry

    reg = Registry("trajectory", "asvctl.trajectories", _entry_from_object)
    for cls in (Sinusoid, CCurve, Line):
        reg.register(cls.family, lambda settings: settings, cls, cls.__doc__.splitlines()[0])
    reg.register("random-sinusoid", _draw_sinusoid, RandomSinusoid, "a sinusoid with parameters drawn from the seed")
    return reg


TRAJECTORIES = _registry()
FAMILIES: dict[str, type[Trajectory]] = {"sinusoid": Sinusoid, "c-curve": CCurve, "line": Line}
TRAJECTORY_NAMES = tuple(TRAJECTORIES.names())


def make_trajectory(spec: str | Trajectory, seed: int = 0, **params: float) -> Trajectory:
    """A trajectory by name or spec (``"sinusoid"``, ``"sinusoid:amplitude=1.5,wavelength=6"``, ``"pkg.mod:Class"``).

    ``params`` are the family's fields (they override the spec's); ``random-sinusoid`` draws its
    parameters from ``seed``. A :class:`Trajectory` is returned as it is.
    """
    if isinstance(spec, Trajectory):
        return spec
    from .registry import parse_spec

    name, parsed = parse_spec(spec)
    if name == "random-sinusoid" and "seed" not in parsed:
        params = {"seed": seed, **params}
    traj = TRAJECTORIES.make(spec, **params)
    if not isinstance(traj, Trajectory):
        raise InputError(f"trajectory '{spec}' built a {type(traj).__name__}, not an asvctl Trajectory")
    _check_numbers(traj, name)
    return traj


def _check_numbers(traj: Trajectory, name: str) -> None:
    for key, value in asdict(traj).items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"trajectory '{name}': {key} must be a finite number, got {value!r}")
    # lengths and speeds a vessel can follow: a speed of 1e-200 m/s divides by zero, 1e6 m/s is not a boat
    for key, low, high, unit in (("speed", 1e-4, 100.0, "m/s"), ("wavelength", 1e-3, 1e6, "m"),
                                 ("radius", 1e-3, 1e6, "m"), ("amplitude", 0.0, 1e6, "m")):
        if hasattr(traj, key) and not low <= getattr(traj, key) <= high:
            raise InputError(f"trajectory '{name}': {key} must be in [{low:g}, {high:g}] {unit}, got "
                             f"{getattr(traj, key)!r}")


def run_length(traj: Trajectory, duration: float | None, dt: float) -> float:
    """The seconds a run of ``traj`` lasts: ``duration`` checked, or the trajectory's default, which must be one
    a run may be too (a day at most: ``c-curve:speed=1e-4`` implies a 26-hour half circle)."""
    from . import checks

    if duration is not None:
        return checks.duration(duration, dt)
    implied = traj.default_duration
    if not (math.isfinite(implied) and dt <= implied <= checks.DURATION_MAX):
        raise InputError(f"trajectory '{traj.family or type(traj).__name__}' implies a {implied:.3g} s run (its "
                         f"default duration), more than {checks.DURATION_MAX:g} s; give --duration or a faster "
                         "speed", argument="duration")
    return implied


def trajectory_from_dict(d: dict[str, Any]) -> Trajectory:
    """Inverse of :meth:`Trajectory.to_dict` (built-in families and registered ones)."""
    d = dict(d)
    family = d.pop("family", None)
    if not isinstance(family, str) or family == "random-sinusoid":
        raise InputError(f"unknown trajectory family {family!r}; use one of {', '.join(FAMILIES)}")
    return TRAJECTORIES.make(family, **d)
