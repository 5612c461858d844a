"""Validation of option values and paths at the edge, before any work starts.

Bottom layer, like :mod:`asvctl.errors`: imports nothing else of asvctl. Every
check raises :class:`~asvctl.errors.InputError` with one line that names the
argument and says what to give instead. ``name`` is the library's argument name
(``repeats``); the error carries it as ``argument`` and the CLI shows the flag (``--repeats``).
"""

from __future__ import annotations

import math
import os
import uuid
from pathlib import Path

from .errors import InputError

#: seeds are handed to NumPy and to torch/SB3, which take 32-bit unsigned seeds
SEED_MAX = 2 ** 32 - 1
#: the longest simulated run [s] (one day): beyond it a run is a mistake, not an experiment
DURATION_MAX = 86_400.0


def _err(name: str, message: str, kind: type[InputError] = InputError) -> InputError:
    """The error, naming ``name`` as its argument when it is one (not a phrase like "NMPC setting q_pos")."""
    return kind(message, argument=name if name.isidentifier() else None)


def short_repr(value) -> str:
    """``repr(value)``, cut to one readable line."""
    text = repr(value)
    return text if len(text) <= 60 and "\n" not in text else text[:57].replace("\n", " ") + "..."


def number(name: str, value, *, low: float | None = None, high: float | None = None,
           low_open: bool = False, high_open: bool = False, unit: str = "") -> float:
    """A finite real number within ``[low, high]`` (open ends where asked); ``unit`` follows the numbers."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(name, f"{name} must be a number, got {short_repr(value)}")
    try:
        v = float(value)
    except OverflowError:  # an integer too large for a float
        raise _err(name, f"{name} must be a finite number, got an integer of {len(str(abs(value)))} digits") from None
    if not math.isfinite(v):
        raise _err(name, f"{name} must be a finite number, got {value!r}")
    u = f" {unit}" if unit else ""
    if low is not None and (v <= low if low_open else v < low):
        raise _err(name, f"{name} must be {'>' if low_open else '>='} {low:g}{u}, got {v:g}{u}")
    if high is not None and (v >= high if high_open else v > high):
        raise _err(name, f"{name} must be {'<' if high_open else '<='} {high:g}{u}, got {v:g}{u}")
    return v


def integer(name: str, value, *, low: int | None = None, high: int | None = None) -> int:
    """An integer within ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise _err(name, f"{name} must be a whole number, got {short_repr(value)}")
    if abs(value) >= 10 ** 20:
        raise _err(name, f"{name} must be a whole number of at most 20 digits, got {short_repr(value)}")
    if low is not None and value < low:
        raise _err(name, f"{name} must be at least {low}, got {short_repr(value)}")
    if high is not None and value > high:
        raise _err(name, f"{name} must be at most {high}, got {short_repr(value)}")
    return int(value)


def seed(value, name: str = "seed") -> int:
    """A seed in ``[0, 2^32 - 1]``."""
    return integer(name, value, low=0, high=SEED_MAX)


def duration(value, dt: float, name: str = "duration") -> float | None:
    """A run length of at least one control step and at most :data:`DURATION_MAX` (None passes)."""
    if value is None:
        return None
    v = number(name, value, low=0.0, low_open=True, unit="s")
    if v < dt - 1e-12:
        raise _err(name, f"{name} must be at least one control step ({dt:g} s), got {v:g} s")
    if v > DURATION_MAX:
        raise _err(name, f"{name} must be at most {DURATION_MAX:g} s (one day), got {v:.12g} s")
    return v


def input_file(path, what: str, name: str, error: type[InputError] = InputError) -> Path:
    """An existing regular file (a folder or a missing path is refused, each with its own message)."""
    p = Path(path)
    if p.is_dir():
        raise _err(name, f"{name} {p} is a folder; give the {what} file itself", error)
    if not p.is_file():
        from .fileio import not_a_file

        raise _err(name, f"{name} {p}: {what} file {not_a_file(p)}", error)
    if not os.access(p, os.R_OK):
        raise _err(name, f"{name} {p}: {what} file is not readable", error)
    return p


def _writable_ancestor(path: Path, name: str) -> None:
    """The nearest existing ancestor of ``path`` must be a folder we can create files in."""
    parent = path.parent
    while not parent.exists():
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        raise _err(name, f"{name} {path}: {parent} is a file, not a folder; choose another path")
    probe = parent / f".asvctl-write-probe-{uuid.uuid4().hex}"
    try:
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise _err(name, f"{name} {path}: cannot write into {parent} ({exc.strerror or exc}); "
                         "choose a writable folder") from None


def output_file(path, name: str = "out") -> Path:
    """A file path that can be written: not a folder, under a writable folder (created when missing)."""
    p = Path(path)
    if p.is_dir():
        raise _err(name, f"{name} {p} is a folder; give a file name, e.g. {p / 'out.parquet'}")
    if p.name in ("", ".", ".."):
        raise _err(name, f"{name} {p}: give a file name")
    if p.exists() and not p.is_file():  # a device, a FIFO, a socket: replacing it would break the system
        raise _err(name, f"{name} {p} is not a regular file (a device, FIFO or socket); give a file name")
    _writable_ancestor(p, name)
    return p


def output_folder(path, name: str = "out") -> Path:
    """A folder path that can be created or replaced: not a file, under a writable folder."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise _err(name, f"{name} {p} is a file; give a folder")
    _writable_ancestor(p, name)
    return p


def outputs_apart(outputs: dict, inputs: dict) -> None:
    """Refuse an output that is, contains, or lies inside one of the inputs (symlinks resolved).

    ``outputs`` and ``inputs`` map the option a user typed (``"out"``, ``"vessel"``) to a path, a list
    of paths or None; an input that is not an existing path (a shipped name, a scenario name) is
    skipped. The one check every command runs before any work, so that no output ever overwrites or
    deletes what the command reads.
    """
    from .fileio import real_path

    def flag(name: str) -> str:
        return name if name.isupper() or name.startswith("-") or " " in name else f"--{name.replace('_', '-')}"

    for oname, out in outputs.items():
        if out is None:
            continue
        o = real_path(out)
        for iname, items in inputs.items():
            for item in items if isinstance(items, (list, tuple)) else [items]:
                if item is None or not str(item).strip() or not Path(str(item)).exists():
                    continue
                i = real_path(item)
                if o == i:
                    raise _err(oname, f"{flag(oname)} {out} is the input {flag(iname)} {item}: writing it would "
                                      f"destroy the input; choose another {flag(oname)}")
                if o in i.parents:
                    raise _err(oname, f"{flag(oname)} {out} holds the input {flag(iname)} {item}: replacing it "
                                      f"would delete the input; choose another {flag(oname)}")
                if i in o.parents:
                    raise _err(oname, f"{flag(oname)} {out} lies inside the input {flag(iname)} {item}; choose "
                                      f"another {flag(oname)}")

