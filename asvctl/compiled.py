"""Compiling CasADi-generated C with the system compiler, cached on disk.

Used by the batched simulator (:mod:`asvctl.sim`) and the NMPC. Libraries live
in ``$ASVCTL_CACHE_DIR`` (default ``~/.cache/asvctl``), keyed by a hash of
what produced them, and are written under a temporary name and renamed. When
no C compiler is found, callers fall back to pure-Python/NumPy or CasADi's
virtual machine.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Callable

from .errors import InputError
from .fileio import atomic_output


def cache_dir() -> Path:
    return Path(os.environ.get("ASVCTL_CACHE_DIR", Path.home() / ".cache" / "asvctl"))


def c_compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def build_library(tag: str, key: str, write_source: Callable[[Path], list[Path]], required: bool = False,
                  flags: tuple[str, ...] = ("-O2",)) -> Path | None:
    """Path of the cached shared library ``tag``-``hash(key)``, compiling it first if needed.

    ``write_source(folder)`` writes the C file(s) into ``folder`` and returns their paths.
    Returns None (or raises :class:`InputError` when ``required``) if no compiler works.
    """
    import casadi as ca

    digest = hashlib.sha256(f"{ca.__version__}|{key}|{' '.join(flags)}".encode()).hexdigest()[:16]
    lib = cache_dir() / f"{tag}-{digest}.so"
    if lib.is_file():
        return lib
    cc = c_compiler()
    if cc is None:
        if required:
            raise InputError("compiling needs a C compiler (cc or gcc) on PATH; install one (apt-get install gcc) "
                             "or choose the uncompiled option")
        return None
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        sources = write_source(Path(tmp))
        out = Path(tmp) / "lib.so"
        res = subprocess.run([cc, "-shared", "-fPIC", *flags, *map(str, sources), "-o", str(out), "-lm"],
                             capture_output=True, text=True)
        if res.returncode != 0:
            if required:
                last = (res.stderr.strip().splitlines() or ["unknown error"])[-1]
                raise InputError(f"compiling {tag} failed: {last}")
            return None
        with atomic_output(lib) as tmp_lib:
            shutil.copy(out, tmp_lib)
    return lib


def c_library(tag: str, source: Path, required: bool = False):
    """A hand-written C file of the package (``source``) compiled with ``-O3`` and cached, as a
    :class:`ctypes.CDLL`; None without a C compiler (callers then use their NumPy path). No fused
    multiply-adds (``-ffp-contract=off``), so a kernel that repeats a NumPy computation gives its numbers on
    every CPU."""
    import ctypes

    text = Path(source).read_text()

    def write(folder: Path) -> list[Path]:
        out = folder / Path(source).name
        out.write_text(text)
        return [out]

    key = f"{tag}|{hashlib.sha256(text.encode()).hexdigest()}"
    lib = build_library(tag, key, write, required=required, flags=("-O3", "-ffp-contract=off"))
    return None if lib is None else ctypes.CDLL(str(lib))
