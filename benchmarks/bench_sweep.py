"""Wall time of a 20-run sweep on 2 local worker processes against 1 (serial), side by side.

    PYTHONPATH=$PWD python benchmarks/bench_sweep.py [--runs 20] [--t-end 5] [--workers 2] [--repeat 3]

The sweep is csl2024's plant-only reaction coefficient r = 15..25 (model error), each run
of --t-end seconds (default: the example's own 5 s, the sweep a user runs; with 1 s runs
the fixed costs of the pool and the table weigh more).  Both sweeps go through :func:`sbcontrol.sweep.run_sweep` with the same
plan (pool start, per-run overhead and the table included), serial first, then parallel,
then serial again (the machine's load drifts); the ratio uses the faster serial time, and
the median over --repeat such rounds is printed (one round scatters by +-0.07 here).  The
two tables must agree (apart from wall times).  Target on a 2-core machine: ratio <= 0.6.
"Runs in flight on average" tells the engine's share apart from the machine's: about the
worker count when the engine keeps every worker busy, whatever the load (on a saturated
machine each run then just takes longer).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

from sbcontrol import sweep
from sbcontrol_core.examples import get_example
from _common import load, machine  # noqa: E402  benchmarks/_common.py


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--t-end", type=float, default=None, help="run length (default: the example's t_end)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3,
                    help="rounds of serial / parallel / serial (the median ratio is printed)")
    a = ap.parse_args()
    ex = get_example("csl2024")
    a.t_end = ex.t_end if a.t_end is None else a.t_end
    axes = [sweep.parse_axis(f"r=15:25:{a.runs}", "--plant-grid", ex)]
    kw = dict(axes=axes, t_end=a.t_end, progress=False, plot=False)
    sweep._warm_up({"example": ex.name, "params": {}, "plant_params": {}, "dt": ex.dt,
                    "M": ex.M})               # compile once, outside both timings
    ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(a.repeat):
            times, tables = {}, {}
            for label, workers in (("serial", 1), ("parallel", a.workers), ("serial again", 1)):
                t0 = time.perf_counter()
                info = sweep.run_sweep(ex, os.path.join(tmp, f"{rep}_{label.replace(' ', '_')}"),
                                       engine=sweep.LocalEngine(workers), **kw)
                times[label] = time.perf_counter() - t0
                tables[label] = [{k: v for k, v in r.items() if k != "wall_time_s"}
                                 for r in info["rows"]]
                busy = sum(r["wall_time_s"] for r in info["rows"])
                print(f"{label:13s} {workers} worker(s): {times[label]:7.2f} s for {a.runs} runs "
                      f"({info['counts']}); runs in flight on average (sum of run wall times / "
                      f"sweep wall time) {busy / times[label]:.2f}", flush=True)
            assert tables["serial"] == tables["parallel"] == tables["serial again"], "tables differ"
            ratios.append(times["parallel"] / min(times["serial"], times["serial again"]))
            print(f"  round {rep + 1}: parallel / serial = {ratios[-1]:.2f}", flush=True)
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f}: parallel / serial = "
          f"{sorted(ratios)[len(ratios) // 2]:.2f} median of {len(ratios)} rounds "
          f"({min(ratios):.2f} .. {max(ratios):.2f}) (target <= 0.6)")


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
