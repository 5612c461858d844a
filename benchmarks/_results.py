"""Shared output of the benchmark scripts: a metric table on stdout and JSON in benchmarks/results/."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np


def median_time(fn: Callable[[], Any], reps: int = 7, inner: int = 1000, warmup: int = 0) -> float:
    """Median over ``reps`` repeats of the mean wall time [s] of one ``fn()`` call (``inner`` calls each)."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(reps):
        tic = time.perf_counter()
        for _ in range(inner):
            fn()
        out.append((time.perf_counter() - tic) / inner)
    return float(np.median(out))


def write_result(name: str, results: dict[str, Any]) -> Path:
    """Write ``results`` as JSON to ``benchmarks/results/<name>`` (a bare name; a path where it says) and say so."""
    path = Path(__file__).parent / "results" / name
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(results, indent=2, default=float) + "\n")
    wall = f" ({results['wall_s']:.0f} s)" if isinstance(results.get("wall_s"), (int, float)) else ""
    print(f"\nwritten {path}{wall}")
    return path


def emit(name: str, results: dict[str, Any], table_keys: Iterable[str] | None = None) -> Path:
    """Print ``table_keys`` (default: every scalar) of ``results`` and write ``results/<name>.json``."""
    keys = list(table_keys) if table_keys is not None else [k for k, v in results.items()
                                                           if isinstance(v, (int, float, str))]
    width = max((len(k) for k in keys), default=0) + 2
    if keys:
        print(f"{'metric':<{width}}{'value':>14}")
    for k in keys:
        v = results[k]
        print(f"{k:<{width}}{v:>14.6g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else f"{k:<{width}}{v!s:>14}")
    path = Path(__file__).parent / "results" / f"{name}.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(results, indent=2, default=float) + "\n")
    return path
