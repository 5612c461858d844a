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


@contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` only if the block completes.

    A failed write leaves neither a partial ``path`` nor the temporary file.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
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


def read_json_file(path, what: str, error: type[InputError] = InputError, missing_hint: str = "") -> Any:
    """Parse the JSON file ``path``; a missing or malformed file raises ``error`` naming ``what`` it should be."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} {path} does not exist{missing_hint}")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise error(f"{what} {path} is not valid JSON ({exc.msg} at line {exc.lineno})") from None
