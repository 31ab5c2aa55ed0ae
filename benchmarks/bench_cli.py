#!/usr/bin/env python
"""Costs a newcomer meets on the command line (issue 21), measured side by side in one run.

1. CPU time (user + system, of the child process) of ``sbcontrol --help``, ``list``,
   ``show``, an input error and an argparse error, next to ``python -c pass`` and
   ``python -c "import numpy"`` (what they cannot go below) and to importing the numerics
   they no longer import (scipy.signal, numba, matplotlib).
2. Ctrl-C: seconds from SIGINT to the one-line message and to the process exit (in-process
   and --fmu when the csl2024 FMUs are built).
3. The figure of a regulation-sized run (3001 samples, 4 PDE components, M = 400): CPU
   time and peak memory of the heat-map page (the figure with the full x minus the same
   figure with x on 3 points), next to one pcolormesh per component as drawn before.

    python benchmarks/bench_cli.py [--skip-startup] [--skip-sigint] [--skip-figure]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import load, machine  # benchmarks/_common.py

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def child_cpu(args, repeat=3):
    """Smallest user + system CPU seconds of ``python args`` over ``repeat`` runs."""
    best = float("inf")
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([PY, *args], capture_output=True, cwd=tempfile.gettempdir())
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        best = min(best, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
    return best


def startup():
    out = os.path.join(tempfile.mkdtemp(), "o")
    cases = [
        ("python -c pass", ["-c", "pass"]),
        ("python -c 'import numpy'", ["-c", "import numpy"]),
        ("sbcontrol --help", ["-m", "sbcontrol.cli", "--help"]),
        ("sbcontrol list", ["-m", "sbcontrol.cli", "list"]),
        ("sbcontrol show automatica2023-regulation",
         ["-m", "sbcontrol.cli", "show", "automatica2023-regulation"]),
        ("sbcontrol run csl2024 --set r=1e6 (range)",
         ["-m", "sbcontrol.cli", "run", "csl2024", "--set", "r=1e6", "--out", out]),
        ("sbcontrol run csl2042 (argparse)", ["-m", "sbcontrol.cli", "run", "csl2042",
                                              "--out", out]),
        ("import scipy.signal, scipy.stats, numba, matplotlib.pyplot (avoided)",
         ["-c", "import scipy.signal, scipy.stats, numba, matplotlib.pyplot"]),
    ]
    print("1. CPU time of a fresh process (best of 3, user + system):")
    base = None
    for label, args in cases:
        cpu = child_cpu(args)
        base = base or cpu
        print(f"   {label:70s} {cpu:6.2f} s  ({cpu / base:4.1f}x python -c pass)")


PROBE = str(ROOT / "tests" / "interrupt_probe.py")    # prints RUNNING once the loop runs


def sigint(extra, label):
    out = tempfile.mkdtemp()
    proc = subprocess.Popen([PY, PROBE, "run", "csl2024", "--t-end", "500", "--out", out,
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ, SBCONTROL_PROBE_SAMPLES="500"))
    if proc.stdout.readline() != "RUNNING\n":
        print(f"   {label}: did not start: {proc.stderr.read()[-300:]}")
        return
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    t0 = time.perf_counter()
    line = proc.stderr.readline()
    while line and "interrupted" not in line:    # e.g. "building the FMUs" before the run
        line = proc.stderr.readline()
    t_line = time.perf_counter() - t0
    proc.wait()
    t_exit = time.perf_counter() - t0
    print(f"   {label:10s} rc {proc.returncode}, message after {t_line:.2f} s, exit after "
          f"{t_exit:.2f} s: {line.strip()[:80]}")


FIGURE = """
import json, resource, sys, time
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from sbcontrol.results import plot_closed_loop
from sbcontrol_core.loop import ClosedLoopResult
mode, out = sys.argv[1], sys.argv[2]
K, M = 3000, (400 if mode != "small" else 2)
t = np.arange(K + 1) * 2e-3
z = np.arange(M + 1) / M
x = np.sin(7 * z)[None, None, :] * np.cos(3 * t)[:, None, None] * np.ones((1, 4, 1))
r = np.column_stack([0.4 * np.cos(5 * t), -0.4 * np.sin(5 * t)])
diag = {"y[1]": r[:, 0], "y[2]": r[:, 1], "r[1]": r[:, 0], "r[2]": r[:, 1],
        "e_y": 1e-3 * np.exp(-t), "e_wo": 1e-2 * np.exp(-t), "e_x": 1e-2 * np.exp(-t)}
res = ClosedLoopResult(example="automatica2023-regulation", time=t,
                       u=np.column_stack([np.cos(t), np.sin(t)]),
                       w=np.column_stack([np.exp(-t)] * 3), x_inf=np.abs(np.cos(3 * t)),
                       diagnostics=diag, x=x)
plt.figure(); plt.close("all")                   # matplotlib loaded before the baseline
from sbcontrol_core.examples import get_example
get_example(res.example).make_system({})         # built by the run already (its labels)
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
c0 = time.process_time()
if mode == "pcolormesh":                         # the heat maps as drawn before issue 21
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 7), constrained_layout=True)
    for i, ax in enumerate(axes):
        ax.pcolormesh(t, z, x[:, i, :].T, shading="auto", cmap="RdBu_r")
    fig.savefig(out + "/pm.png", dpi=110)
else:
    plot_closed_loop(res, out + "/closed_loop.png", formats=("png", "pdf", "svg"))
cpu = time.process_time() - c0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"cpu": cpu, "rss_mb": (rss - rss0) / 1024}))
"""


def figure():
    res = {}
    for mode in ("small", "full", "pcolormesh"):
        out = tempfile.mkdtemp()
        proc = subprocess.run([PY, "-c", FIGURE, mode, out], capture_output=True, text=True)
        res[mode] = json.loads(proc.stdout.strip().splitlines()[-1])
    d_cpu = res["full"]["cpu"] - res["small"]["cpu"]
    d_mb = res["full"]["rss_mb"] - res["small"]["rss_mb"]
    print("3. Regulation-sized figure (3001 samples x 4 x 401), png + pdf + svg, two pages:")
    print(f"   whole figure, x on 3 points: {res['small']['cpu']:.2f} s CPU, "
          f"+{res['small']['rss_mb']:.0f} MB peak RSS")
    print(f"   whole figure, full x:        {res['full']['cpu']:.2f} s CPU, "
          f"+{res['full']['rss_mb']:.0f} MB peak RSS")
    print(f"   -> the heat maps add {d_cpu:.2f} s CPU and {d_mb:.0f} MB")
    print(f"   before (one pcolormesh per component, PNG only at 110 dpi): "
          f"{res['pcolormesh']['cpu']:.2f} s CPU, +{res['pcolormesh']['rss_mb']:.0f} MB")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip-startup", action="store_true")
    ap.add_argument("--skip-sigint", action="store_true")
    ap.add_argument("--skip-figure", action="store_true")
    a = ap.parse_args()
    if not a.skip_startup:
        startup()
    if not a.skip_sigint:
        print("2. Ctrl-C during a csl2024 run:")
        sigint([], "in-process")
        fmu = ROOT / "fmus" / "build" / "M30" / "csl2024_plant.fmu"
        if fmu.exists():
            sigint(["--fmu"], "--fmu")
        else:
            print("   --fmu: skipped (python build_fmu.py csl2024 first)")
    if not a.skip_figure:
        figure()


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
