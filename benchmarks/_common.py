"""What every benchmark prints: the machine and its load, and timings interleaved.

The machine is shared (2 cores, other jobs): a benchmark that times A, then B, then
compares them measures the load as much as the code.  :func:`interleaved` runs the
candidates in turns (A B C A B C ...) and keeps each one's best, so a load spike hits
all of them alike; :func:`machine` is the line that says under which load the figures
were taken (load average before and after).
"""
from __future__ import annotations

import os
import platform
import time

__all__ = ["machine", "load", "interleaved", "per_call"]


def load() -> str:
    """The 1-minute load average and the core count, e.g. ``load 1.93 / 2 cores``."""
    return f"load {os.getloadavg()[0]:.2f} / {os.cpu_count()} cores"


def machine() -> str:
    """One line: processor, cores, Python, the load average now."""
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, load average {os.getloadavg()[0]:.2f} "
            f"{os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")


def interleaved(candidates: dict, repeat: int = 3, measure=None) -> dict:
    """{name: best value} over ``repeat`` rounds, each round running every candidate once
    in turn.  ``candidates``: name -> callable; ``measure(result, wall)`` -> the value to
    minimise (default: the wall time of the call)."""
    best = {name: float("inf") for name in candidates}
    for _ in range(repeat):
        for name, fn in candidates.items():
            t0 = time.perf_counter()
            out = fn()
            wall = time.perf_counter() - t0
            value = wall if measure is None else measure(out, wall)
            best[name] = min(best[name], value)
    return best


def per_call(fns: dict, n: int, repeat: int = 5) -> dict:
    """{name: best seconds per call} of ``n`` calls, the candidates interleaved."""
    for fn in fns.values():
        fn()                                    # warm (numba, caches)

    def block(fn):
        def run():
            for _ in range(n):
                fn()
        return run
    return {k: v / n for k, v in interleaved({k: block(f) for k, f in fns.items()},
                                             repeat).items()}
