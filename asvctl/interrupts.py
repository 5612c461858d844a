"""Ctrl-C that reaches the caller even while a CasADi solver runs.

With Python's default SIGINT handler, a KeyboardInterrupt raised while CasADi evaluates a
function is swallowed inside CasADi: measured on the NMPC loop (benchmarks/sigint_nmpc.py), 5 of 30 SIGINTs
reached the caller, so a compare with ``nmpc`` often could not be stopped. :func:`install` (the CLI calls it)
puts a handler in place that raises KeyboardInterrupt as usual, except inside a
:func:`protected` section (around each CasADi call): there it only records the signal, and
the section raises KeyboardInterrupt when the call has returned.

Bottom layer: imports nothing of asvctl. Without :func:`install`, :func:`protected` does
nothing, so library users keep whatever SIGINT handling their program has.
"""

from __future__ import annotations

import signal
import threading

_state = {"depth": 0, "pending": False, "received": 0}


def _handler(signum, frame) -> None:
    _state["received"] += 1
    if _state["depth"]:
        _state["pending"] = True  # raised by protected() once the C call has returned
        return
    raise KeyboardInterrupt


def install() -> None:
    """Install the handler for SIGINT and SIGTERM (main thread only; elsewhere signals cannot be handled).

    SIGTERM (``kill``, a scheduler ending a job) is handled like Ctrl-C: the finished work is kept, locks and
    staging folders are removed on the way out.
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _handler)
        signal.signal(signal.SIGTERM, _handler)


def received() -> int:
    """How many SIGINT/SIGTERM the handler has seen (0 without :func:`install`).

    A KeyboardInterrupt raised where a library swallows it (a ``__del__``, a C callback) is lost;
    a loop that compares this count with its value at the start stops at its next boundary anyway.
    """
    return _state["received"]


def check_since(start: int) -> None:
    """Raise KeyboardInterrupt if a signal arrived since ``received()`` was ``start``."""
    if _state["received"] != start:
        raise KeyboardInterrupt


class protected:
    """``with protected(): solver()`` -- a SIGINT during the block is raised after it."""

    __slots__ = ()

    def __enter__(self) -> None:
        _state["depth"] += 1

    def __exit__(self, *exc) -> None:
        _state["depth"] -= 1
        if _state["pending"] and not _state["depth"]:
            _state["pending"] = False
            raise KeyboardInterrupt
