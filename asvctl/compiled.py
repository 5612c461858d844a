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
    """``$ASVCTL_CACHE_DIR`` (an empty value: unset), else ``~/.cache/asvctl``; absolute (a library is loaded
    by its path, and a bare name would send the loader to the system's library path)."""
    return Path(os.environ.get("ASVCTL_CACHE_DIR") or Path.home() / ".cache" / "asvctl").expanduser().absolute()


def _digest_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _intact(lib: Path) -> bool:
    """The cached library is the one written: its SHA-256 is the one recorded beside it when it was written (a
    truncated or altered file would crash the process that loads it, not raise)."""
    sidecar = lib.with_name(lib.name + ".sha256")
    try:
        return sidecar.read_text().strip() == _digest_file(lib)
    except OSError:
        return False


_WARNED: set[str] = set()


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
    folder = cache_dir()
    lib = folder / f"{tag}-{digest}.so"
    if lib.is_file() and _intact(lib):
        return lib
    cc = c_compiler()
    if cc is None:
        if required:
            raise InputError("compiling needs a C compiler (cc or gcc) on PATH; install one (apt-get install gcc) "
                             "or choose the uncompiled option")
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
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
            sidecar = lib.with_name(lib.name + ".sha256")
            with atomic_output(sidecar) as tmp_sum:  # the checksum first: a library without one is rebuilt
                Path(tmp_sum).write_text(_digest_file(out) + "\n")
            with atomic_output(lib) as tmp_lib:
                shutil.copy(out, tmp_lib)
    except OSError as exc:
        message = (f"the compile cache {folder} cannot be written ({exc.strerror or exc}); set ASVCTL_CACHE_DIR to a "
                   "writable folder")
        if required:
            raise InputError(message) from None
        if str(folder) not in _WARNED:  # once per process: the uncompiled path is taken
            _WARNED.add(str(folder))
            import warnings

            from .errors import AsvctlWarning

            warnings.warn(message + "; running uncompiled (slower)", AsvctlWarning, stacklevel=3)
        return None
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
