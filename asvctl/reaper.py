"""A watchdog that takes a process's children with it when it dies, even by ``kill -9``.

A local Ray started by a sweep's driver (its GCS, raylet and workers) outlives a driver killed with
SIGKILL by a minute or more, holding the machine's cores. ``asvctl sweep`` starts this file as a
separate process beside its local Ray (``python reaper.py DRIVER_PID``); the watchdog learns the
driver's descendants every half second while the driver lives and, once it is gone, kills every one of
them that is still the same process (same start time), with the processes they started since.

Standard library only, so it starts in milliseconds and never imports asvctl. Linux only: it reads
``/proc``; elsewhere :func:`start` returns ``None`` and Ray's own clean-up applies.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

EVERY_S = 0.5


def _stat(pid: int) -> tuple[int, int, str] | None:
    """(parent pid, start time in clock ticks, state) of a live process; None when it is gone or a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            text = fh.read()
    except OSError:
        return None
    rest = text[text.rfind(")") + 2:].split()  # the command name may hold spaces and parentheses
    if rest[0] in ("Z", "X"):
        return None
    return int(rest[1]), int(rest[19]), rest[0]


def _table() -> dict[int, tuple[int, int]]:
    """Every live process: pid -> (parent pid, start time)."""
    table = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (st := _stat(int(entry))) is not None:
            table[int(entry)] = (st[0], st[1])
    return table


def descendants(pid: int, table: dict[int, tuple[int, int]] | None = None) -> dict[int, int]:
    """The live descendants of ``pid``: pid -> start time."""
    table = _table() if table is None else table
    children: dict[int, list[int]] = {}
    for child, (parent, _) in table.items():
        children.setdefault(parent, []).append(child)
    found, todo = {}, [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found[child] = table[child][1]
                todo.append(child)
    return found


def watch(driver: int, every_s: float = EVERY_S) -> list[int]:
    """Follow ``driver`` until it is gone, then kill its descendants; the pids killed."""
    me = os.getpid()
    first = _stat(driver)
    if first is None:
        return []
    born = first[1]
    known: dict[int, int] = {}
    while (st := _stat(driver)) is not None and st[1] == born:
        table = _table()
        known = {p: t for p, t in known.items() if p in table and table[p][1] == t}  # drop the finished
        known.update(descendants(driver, table))
        time.sleep(every_s)
    killed: list[int] = []
    for _ in range(3):  # a dying raylet may start a worker or two more
        table = _table()
        targets = {p: t for p, t in known.items() if p in table and table[p][1] == t}
        for p in list(targets):
            targets.update(descendants(p, table))
        targets.pop(me, None)
        if not targets:
            break
        for p in targets:
            try:
                os.kill(p, signal.SIGKILL)
                killed.append(p)
            except OSError:
                pass
        known = targets
        time.sleep(0.2)
    return killed


def start(driver: int | None = None) -> subprocess.Popen | None:
    """Start a watchdog for ``driver`` (this process by default); None where ``/proc`` does not exist."""
    if not os.path.isdir("/proc/self"):
        return None
    driver = os.getpid() if driver is None else driver
    return subprocess.Popen([sys.executable, "-S", os.path.abspath(__file__), str(driver)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # not in the driver's process group: Ctrl-C is the driver's


def stop(proc: subprocess.Popen | None) -> None:
    """Stop a watchdog whose driver finished on its own (its clean-up already done)."""
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch(int(sys.argv[1]))
