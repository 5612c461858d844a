"""File helpers every writer and reader shares: atomic outputs and JSON files with typed errors.

Bottom layer, like :mod:`asvctl.errors`: imports nothing else of asvctl.
"""

from __future__ import annotations

import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from .errors import InputError


def real_path(path: str | os.PathLike) -> Path:
    """``path`` absolute with every symlink resolved: an output given as a link writes the link's target,
    and ``.`` has a name and a parent."""
    return Path(os.path.realpath(os.fspath(path)))


def side_name(path: Path, tag: str) -> Path:
    """A hidden sibling of ``path`` (``.NAME.TAG``) whose name stays within the 255-byte limit of a file name."""
    name = path.name
    if len(f".{name}.{tag}".encode()) > 255:
        import hashlib

        digest = hashlib.sha1(name.encode()).hexdigest()[:12]
        name = f"{name.encode()[:120].decode(errors='ignore')}~{digest}"
    return path.with_name(f".{name}.{tag}")


@contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` only if the block completes.

    A failed write leaves neither a partial ``path`` nor the temporary file. A symlink at ``path``
    is followed: its target is written, the link stays.
    """
    path = real_path(path)
    tmp = side_name(path, f"{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    with atomic_output(path) as tmp:
        tmp.write_text(text)


def not_a_file(path: Path) -> str:
    """Why ``path``, which is not a regular file, cannot be read as one: "does not exist" or what it is instead."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except OSError:
        return "does not exist"
    for test, kind in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a device"),
                       (stat.S_ISBLK, "a device")):
        if test(mode):
            return f"is {kind}, not a file"
    return "is not a regular file"


def read_json_file(path, what: str, error: type[InputError] = InputError, missing_hint: str = "") -> Any:
    """Parse the JSON file ``path``; a missing or malformed file raises ``error`` naming ``what`` it should be."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{what} {path} is a folder; give the file itself")
    if not path.is_file():
        why = not_a_file(path)
        raise error(f"{what} {path} {why}{missing_hint if why == 'does not exist' else ''}")
    try:
        return json.loads(path.read_text(), parse_constant=_no_constant, parse_int=bounded_int,
                          object_pairs_hook=_no_duplicates)
    except RecursionError:
        raise error(f"{what} {path} is nested too deeply to be a settings file; fix the file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = f" ({exc.msg} at line {exc.lineno})" if isinstance(exc, json.JSONDecodeError) else " (not UTF-8 text)"
        raise error(f"{what} {path} is not valid JSON{where}") from None
    except ValueError as exc:  # NaN / Infinity, which JSON does not have
        raise error(f"{what} {path}: {exc}") from None


def read_table_file(path, what: str) -> dict:
    """A table of settings from a TOML (``.toml``), YAML (``.yaml``/``.yml``) or JSON file (``what`` names it)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"--config {path} is a folder; give the {what} file itself", argument="config")
    if not path.is_file():
        raise InputError(f"--config {path}: {what} file {not_a_file(path)}", argument="config")
    suffix = path.suffix.lower()
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise InputError(f"{path} is not a text file; give a TOML, YAML or JSON {what} file") from None
    try:
        if suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        elif suffix in (".yaml", ".yml"):
            try:
                import yaml
            except ImportError:
                raise InputError(f"YAML {what} files need PyYAML (pip install pyyaml); or write it as TOML") from None
            data = yaml.safe_load(text)
        elif suffix == ".json":
            data = loads_bounded(text)
        else:
            raise InputError(f"{path}: unknown {what} file type '{suffix}'; use .toml, .yaml or .json")
    except InputError:
        raise
    except Exception as exc:  # tomllib, yaml and json each raise their own error type
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path} is not valid {suffix[1:].upper()} ({first}); fix the file") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: a {what} file holds a table of settings, not {type(data).__name__}")
    return data


#: the longest integer a settings file or option may hold (digits): 2**64 - 1 (a 64-bit seed) has 20; beyond
#: that no asvctl setting makes sense, and far beyond it Python's float() of it overflows
MAX_INT_DIGITS = 20


def bounded_int(text: str) -> int:
    """A JSON integer of at most :data:`MAX_INT_DIGITS` digits; a longer one is a one-line error."""
    digits = len(text.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise ValueError(f"an integer of {digits} digits (at most {MAX_INT_DIGITS})")
    return int(text)


def loads_bounded(text: str, allow_nan: bool = False):
    """``json.loads`` with bounded integers and a depth limit, and no NaN/Infinity unless ``allow_nan`` (the
    metadata asvctl writes itself may hold NaN: an evaluation that did not happen); ValueError on each."""
    try:
        if allow_nan:
            return json.loads(text, parse_int=bounded_int)
        return json.loads(text, parse_constant=_no_constant, parse_int=bounded_int, object_pairs_hook=_no_duplicates)
    except RecursionError:
        raise ValueError("nested too deeply") from None


def _no_duplicates(pairs):
    """A JSON object, refusing a key given twice (the second would silently win)."""
    out = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"the key {k!r} is given twice")
        out[k] = v
    return out


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number; write a finite number")


class FolderBusyError(InputError):
    """Another process holds the folder's lock."""


@contextmanager
def folder_lock(path: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on the output folder ``path`` (a ``.NAME.lock`` file beside it).

    A second writer is refused at once, not queued. The lock is an ``flock``, so a killed
    writer releases it with its process; the lock file is removed on the way out.
    """
    import fcntl

    path = real_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = side_name(path, "lock")
    fh = open(lock, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusyError(f"{path} is being written by another asvctl process; wait for it to finish "
                                  "or choose another folder") from None
        try:
            yield
        finally:
            lock.unlink(missing_ok=True)
    finally:
        fh.close()


def stale_staging(path: Path) -> list[Path]:
    """Staging folders of ``path`` left by killed writers (call while holding :func:`folder_lock`)."""
    import glob

    old, partial = side_name(path, "old-"), side_name(path, "partial-")
    return sorted([*path.parent.glob(glob.escape(old.name) + "*"), *path.parent.glob(glob.escape(partial.name) + "*")])


@contextmanager
def staged_folder(path: str | os.PathLike, *, replace: bool = False) -> Iterator[Path]:
    """Build a folder under a temporary name and move it to ``path`` only when the block completes.

    ``path`` is never seen half-written: it is absent, the previous complete folder, or the new
    complete one. An existing non-empty ``path`` is refused unless ``replace``; then it is swapped
    out after the new folder is complete. A failed block removes the staging folder. Staging folders
    of killed writers are removed first (the lock proves their writers are gone).
    """
    import shutil

    path = real_path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path} is a file; give a folder")
    here = real_path(os.getcwd())
    if path == here or path in here.parents:
        raise InputError(f"{path} is the folder you are working in (or holds it): it is replaced as a whole when "
                         "complete; give a new subfolder, e.g. out/compare", argument="out_dir",
                         cli_message=f"--out {path} is the folder you are working in (or holds it): it is replaced "
                                     "as a whole when complete; give a new subfolder, e.g. --out out/compare")
    with folder_lock(path):
        for old in stale_staging(path):
            if old.name.startswith(side_name(path, "old-").name) and not path.exists():
                os.replace(old, path)  # killed between the two renames: put the complete old folder back
            else:
                shutil.rmtree(old, ignore_errors=True)
        if path.is_dir() and any(path.iterdir()) and not replace:
            raise InputError(f"{path} already holds files; pass replace=True to replace it, or choose another folder",
                             cli_message=f"{path} already holds files; pass --force to replace it, "
                                         "or choose another --out")
        stage = side_name(path, f"partial-{os.getpid()}")
        stage.mkdir()
        try:
            yield stage
            if path.exists():
                trash = side_name(path, f"old-{os.getpid()}")
                os.replace(path, trash)
                os.replace(stage, path)
                shutil.rmtree(trash, ignore_errors=True)
            else:
                os.replace(stage, path)
        finally:
            if stage.exists():
                shutil.rmtree(stage, ignore_errors=True)
