#!/usr/bin/env python
"""Time to the first results of an FMU in a fresh process, with the numba cache the FMU
bundles and without it (SBCONTROL_JIT_CACHE=0: the slave leaves it unused and numba
compiles, as before 2026-12-25), side by side.

    python benchmarks/bench_fmu_start.py [--examples csl2024 automatica2023-regulation] [--repeat 2]

Each FMU of the examples (built once into a temporary folder) is simulated for 0.01 s by
fmpy's simulate_fmu in a new Python process (each process unzips the FMU afresh), the two
variants interleaved, best of --repeat; printed: wall and CPU seconds of the process
(imports, instantiate, kernel load, compile or cache load, a few steps).  Timing only.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from _common import load, machine  # noqa: E402  benchmarks/_common.py

CHILD = """
import sys
from fmpy import simulate_fmu
simulate_fmu(sys.argv[1], stop_time=0.01, output_interval=2e-3)
"""


def _run(path, cache):
    env = dict(os.environ, SBCONTROL_JIT_CACHE="1" if cache else "0")
    t0 = time.perf_counter()
    before = os.times()
    subprocess.run([sys.executable, "-c", CHILD, str(path)], env=env, check=True,
                   capture_output=True)
    after = os.times()
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return time.perf_counter() - t0, cpu


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", nargs="+", default=["csl2024", "automatica2023-regulation"])
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    from fmus.build import build_example
    from sbcontrol_core.examples import get_example
    print(f"{'FMU':44s} {'bundled cache: wall / CPU s':>28s} {'compiling: wall / CPU s':>26s}  ratio (CPU)")
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.examples:
            paths = build_example(name, get_example(name).M, os.path.join(tmp, name))
            for kind, path in paths.items():
                best = {True: (1e9, 1e9), False: (1e9, 1e9)}
                for _ in range(a.repeat):
                    for cache in (True, False):
                        best[cache] = min(best[cache], _run(path, cache), key=lambda r: r[1])
                (w1, c1), (w0, c0) = best[True], best[False]
                print(f"{path.name:44s} {w1:12.1f} / {c1:5.1f}      {w0:12.1f} / {c0:5.1f}      "
                      f"{c1 / c0:5.2f}", flush=True)


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
