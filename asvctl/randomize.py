"""Domain randomisation: which plant each training episode simulates (docs/drl.md, "Domain randomisation").

A spec (JSON, ``"schema": "asvctl.randomize/1"``)::

    {"scale": {"m11": [0.7, 1.3], "d11": [0.7, 1.3], ...},      # the model's value times U[lo, hi]
     "set":   {"thrust_lag": [0.0, 0.4], "actuation_delay": [0, 1], ...}}   # U[lo, hi] (delays: whole steps)

``scale`` takes the identifiable parameters m11..d33, the quadratic drags dq11..dq33, the thrust
lag and the dead band (scaling a zero leaves it zero); ``set`` takes any plant effect (thrust_lag,
dq11..dq33, reverse_efficiency, dead_band, actuation_delay, measurement_delay) and replaces the
vessel's value; ``around`` takes the same effects and *adds* U[lo, hi] to the vessel's value (clamped
to what the effect can be: a lag or a delay at least 0, a reverse efficiency at most 1), so a spec of
``scale`` and ``around`` randomises around whatever vessel it is applied to (the identified one, not
the Roboat: ``examples/randomize-relative.json``). ``nominal_fraction`` (default 0) is the share of
episodes that simulate the model itself. ``identified:K`` draws every identified parameter uniformly
within K standard errors of a vessel file's identification: m11..d33, the quadratic drags, and the
actuator effects it estimated (thrust lag, reverse efficiency; a dead band within its profile interval).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError, VesselFileError
from .model import EFFECT_LIMITS, VesselParams

RANDOMIZE_SCHEMA = "asvctl.randomize/1"
SCALABLE = ("m11", "m22", "m33", "d11", "d22", "d33", "dq11", "dq22", "dq33", "thrust_lag", "dead_band")
SETTABLE = ("thrust_lag", "dq11", "dq22", "dq33", "reverse_efficiency", "dead_band", "actuation_delay",
            "measurement_delay")
INTEGER = ("actuation_delay", "measurement_delay")
MIN_REVERSE = 0.05  # the clamp of a drawn reverse efficiency (the vessel file's range is open at 0)
#: seed of the fixed perturbed plants of the in-training evaluation
EVAL_PLANT_SEED = 0xE7A1


@dataclass(frozen=True)
class Randomization:
    """Ranges per parameter: ``scale`` multiplies the model's value, ``set`` replaces it, ``around`` adds to it."""

    scale: dict[str, tuple[float, float]] = field(default_factory=dict)
    set: dict[str, tuple[float, float]] = field(default_factory=dict)
    source: str = ""
    nominal_fraction: float = 0.0
    around: dict[str, tuple[float, float]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {"schema": RANDOMIZE_SCHEMA, "scale": {k: list(v) for k, v in self.scale.items()},
               "set": {k: list(v) for k, v in self.set.items()}, "nominal_fraction": self.nominal_fraction,
               "source": self.source}
        if self.around:
            out["around"] = {k: list(v) for k, v in self.around.items()}
        return out

    @classmethod
    def from_dict(cls, d: Any, source: str = "randomisation spec") -> "Randomization":
        if not isinstance(d, dict):
            raise InputError(f"{source}: a randomisation spec must be a JSON object")
        if d.get("schema", RANDOMIZE_SCHEMA) != RANDOMIZE_SCHEMA:
            raise InputError(f"{source}: schema {d['schema']!r} is not {RANDOMIZE_SCHEMA}")
        unknown = sorted(set(d) - {"schema", "scale", "set", "around", "source", "nominal_fraction"})
        if unknown:
            raise InputError(f"{source}: unknown key '{unknown[0]}'; a spec has scale, set, around and "
                             "nominal_fraction")
        nominal = d.get("nominal_fraction", 0.0)
        if isinstance(nominal, bool) or not isinstance(nominal, (int, float)) or not 0 <= nominal < 1:
            raise InputError(f"{source}: nominal_fraction must be in [0, 1), got {nominal!r}")
        out = {}
        for part, allowed in (("scale", SCALABLE), ("set", SETTABLE), ("around", SETTABLE)):
            ranges = d.get(part, {})
            if not isinstance(ranges, dict):
                raise InputError(f"{source}: {part} must be an object of name: [low, high]")
            bad = sorted(set(ranges) - set(allowed))
            if bad:
                raise InputError(f"{source}: {part} has unknown parameter '{bad[0]}'; it takes {', '.join(allowed)}")
            checked = {}
            for name, rng in ranges.items():
                if not (isinstance(rng, (list, tuple)) and len(rng) == 2
                        and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                for x in rng)):
                    raise InputError(f"{source}: {part}.{name} must be [low, high], got {rng!r}")
                lo, hi = float(rng[0]), float(rng[1])
                if lo > hi:
                    raise InputError(f"{source}: {part}.{name} is inverted ([{lo:g}, {hi:g}]); write [low, high]")
                if part == "scale" and lo <= 0:
                    raise InputError(f"{source}: scale.{name} must be > 0, got [{lo:g}, {hi:g}]")
                if part != "scale" and name in INTEGER and not (lo.is_integer() and hi.is_integer()):
                    raise InputError(f"{source}: {part}.{name} is a whole number of steps, got [{lo:g}, {hi:g}]")
                checked[name] = (lo, hi)
            out[part] = checked
        both = sorted(set(out["set"]) & set(out["around"]))
        if both:
            raise InputError(f"{source}: {both[0]} is in both set and around; give it one range")
        spec = cls(out["scale"], out["set"], str(d.get("source", source)), float(nominal), out["around"])
        spec.check(VesselParams())
        return spec

    def check(self, base: VesselParams) -> None:
        """Refuse a range that reaches outside what a plant around ``base`` can be (both corners of every
        range), here rather than mid-training: e.g. a dead band above this vessel's f_max."""
        for corner in (0, 1):
            try:
                self._apply(base, {k: v[corner] for k, v in self.scale.items()},
                            {k: v[corner] for k, v in self.set.items()},
                            {k: v[corner] for k, v in self.around.items()})
            except VesselFileError as exc:
                raise InputError(f"{self.source}: {exc} (a corner of the randomisation around this vessel)",
                                 argument="randomize") from None

    def _apply(self, base: VesselParams, scales: dict[str, float], values: dict[str, float],
               offsets: dict[str, float] | None = None) -> VesselParams:
        changes = {k: getattr(base, k) * s for k, s in scales.items()}
        changes.update({k: int(round(v)) if k in INTEGER else v for k, v in values.items()})
        for k, off in (offsets or {}).items():
            lo, hi = EFFECT_LIMITS[k]
            hi = min(hi, base.f_max) if k == "dead_band" else hi
            lo = MIN_REVERSE if k == "reverse_efficiency" else lo
            v = min(max(changes.get(k, getattr(base, k)) + off, lo), hi)
            changes[k] = int(round(v)) if k in INTEGER else v
        return replace(base, **changes)

    def draw(self, rng: np.random.Generator, base: VesselParams) -> VesselParams:
        """One plant around ``base``; always the same number of draws, in a fixed order."""
        nominal = rng.uniform() < self.nominal_fraction
        scales = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in self.scale.items()}
        values = {}
        for k, (lo, hi) in self.set.items():
            values[k] = float(rng.integers(int(lo), int(hi) + 1)) if k in INTEGER else float(rng.uniform(lo, hi))
        offsets = {}  # drawn after the others: a spec without `around` draws what it drew before
        for k, (lo, hi) in self.around.items():
            offsets[k] = float(rng.integers(int(lo), int(hi) + 1)) if k in INTEGER else float(rng.uniform(lo, hi))
        return base if nominal else self._apply(base, scales, values, offsets)

    def evaluation_plants(self, base: VesselParams, k: int = 2) -> list[VesselParams]:
        """The fixed plants of the in-training evaluation: ``base`` and ``k`` perturbed draws from a fixed seed."""
        rng = np.random.default_rng(EVAL_PLANT_SEED)
        perturbed = replace(self, nominal_fraction=0.0)
        return [base] + [perturbed.draw(rng, base) for _ in range(k)]


def load_randomization(spec: str | Path | dict | Randomization | None, vessel=None) -> Randomization | None:
    """A spec from a JSON file, a dict, or ``identified:K`` (K standard errors of ``vessel``'s identification)."""
    from .fileio import read_json_file

    if spec is None or isinstance(spec, Randomization):
        return spec
    if isinstance(spec, dict):
        return Randomization.from_dict(spec)
    text = str(spec)
    if text.startswith("identified:"):
        try:
            k = float(text.split(":", 1)[1])
        except ValueError:
            k = float("nan")
        if not (math.isfinite(k) and k > 0):
            raise InputError(f"randomize '{text}': K must be a positive number of standard errors, "
                             "e.g. identified:2", argument="randomize")
        if vessel is None:
            raise InputError("randomize identified:K needs a vessel file with an identification block "
                             "(written by `asvctl identify`)", argument="randomize",
                             cli_message="--randomize identified:K needs --vessel FILE written by `asvctl identify`")
        from .model import read_vessel_file

        params, ident = read_vessel_file(vessel)
        se = (ident or {}).get("standard_errors")
        if not isinstance(se, dict) or not all(isinstance(se.get(n), (int, float)) for n in SCALABLE[:6]):
            raise InputError(f"{vessel} has no identification standard errors; write it with `asvctl identify`")
        scale = {}
        for n in SCALABLE[:6]:
            rel = k * float(se[n]) / getattr(params, n)
            scale[n] = (max(1.0 - rel, 0.05), 1.0 + rel)
        around = {}
        extra = ident.get("extra_estimates") or {}
        for n in ("dq11", "dq22", "dq33"):  # the quadratic drags, where identification kept them
            e = extra.get(n)
            if isinstance(e, dict) and getattr(params, n) > 0 and isinstance(e.get("standard_error"), (int, float)):
                around[n] = (-k * float(e["standard_error"]), k * float(e["standard_error"]))
        for n, rec in (ident.get("actuator") or {}).items():  # the actuator effects it estimated
            if not isinstance(rec, dict) or rec.get("status") != "estimated" or n not in SETTABLE:
                continue
            if isinstance(rec.get("standard_error"), (int, float)):
                around[n] = (-k * float(rec["standard_error"]), k * float(rec["standard_error"]))
            elif isinstance(rec.get("interval_95"), list) and len(rec["interval_95"]) == 2:  # a profile's interval
                lo, hi = (float(x) for x in rec["interval_95"])
                around[n] = (lo - getattr(params, n), hi - getattr(params, n))
        return Randomization(scale, {}, f"identified:{k:g} ({vessel})", 0.0, around)
    data = read_json_file(Path(text), "randomisation spec", InputError)
    spec = Randomization.from_dict(data, source=text)
    if vessel is not None:
        overridden(spec, vessel)
    return spec


def overridden(spec: Randomization, vessel) -> list[str]:
    """Warn (and return the lines) where ``spec``'s ``set`` ranges leave out the value the vessel file holds for
    an effect: those episodes simulate another boat than the one identified (a spec written around the Roboat,
    applied to an identified vessel, replaces what identification found)."""
    import warnings

    from .errors import AsvctlWarning
    from .model import load_vessel

    params = load_vessel(vessel)
    lines = []
    for name, (lo, hi) in spec.set.items():
        value = getattr(params, name, None)
        if isinstance(value, (int, float)) and not lo <= value <= hi:
            share = 1.0 - spec.nominal_fraction
            lines.append(f"--randomize {spec.source}: set {name} in [{lo:g}, {hi:g}] leaves out the vessel file's "
                         f"{name} = {value:g}: {share:.0%} of the episodes simulate another boat than {vessel}; "
                         f"centre the range on {value:g} (or scale it) to randomise around the identified boat")
    for line in lines:
        warnings.warn(line, AsvctlWarning, stacklevel=2)
    return lines
