#!/usr/bin/env python
"""What the figure of a run costs (issue 20/21: the plot adds <= 1 s and <= 50 MB).

The regulation-sized synthetic run of ``bench_cli.py`` (3001 samples, 4 PDE components
at M = 400, two pages) is plotted in a fresh process per measurement, once with the
full x and once with x on 3 points, per format set (PNG alone; PNG + PDF + SVG, the
command line's default), the cases interleaved over ``--repeat`` rounds (best CPU time
of each; peak RSS added by the plot).  "heat maps add" = full - 3 points: what drawing
x costs; "whole figure" includes matplotlib's import and the signal panels.

Baseline (e430a64, this script, best of 1, load 9): PNG + PDF + SVG whole figure 16.4 s
CPU, +286 MB peak RSS, heat maps add 2.6 s and ~0 MB; PNG alone 5.8 s, +170 MB, heat maps
0.5 s (issue 21, quieter: heat maps +2.2 s).  After (heat maps embedded unresampled in
PDF/SVG, same load): PNG + PDF + SVG 12.5 s, +225 MB, heat maps 1.3 s and +5 MB; PNG
alone 5.7 s, +170 MB, heat maps ~0 s.  The noise at this load is +-1.5 s.

    python benchmarks/bench_figures.py [--repeat 2]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import load, machine  # noqa: E402
from bench_cli import FIGURE  # noqa: E402

# bench_cli's script with the formats as a third argument, and the matplotlib import in
# the measurement (a run pays it once, for its figure)
SCRIPT = FIGURE.replace('plt.figure(); plt.close("all")                   # matplotlib loaded '
                        'before the baseline\n', '').replace(
    'formats=("png", "pdf", "svg")', 'formats=tuple(sys.argv[3].split(","))')
SCRIPT = SCRIPT.replace("import matplotlib\nmatplotlib.use(\"Agg\")\nimport matplotlib.pyplot "
                        "as plt\n", "")
SCRIPT = SCRIPT.replace('c0 = time.process_time()\n',
                        'c0 = time.process_time()\nimport matplotlib\nmatplotlib.use("Agg")\n'
                        'import matplotlib.pyplot as plt\n')


def run(mode, formats):
    with tempfile.TemporaryDirectory() as out:
        proc = subprocess.run([sys.executable, "-c", SCRIPT, mode, out, formats],
                              capture_output=True, text=True)
        if proc.returncode:
            raise SystemExit(proc.stderr[-2000:])
        return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args(argv)
    print(machine())
    cases = [(m, f) for f in ("png", "png,pdf,svg") for m in ("small", "full")]
    best = {c: {"cpu": float("inf"), "rss_mb": float("inf")} for c in cases}
    for _ in range(a.repeat):
        for c in cases:
            r = run(*c)
            best[c] = {k: min(best[c][k], r[k]) for k in r}
    print(f"regulation-sized figure (3001 samples x 4 x 401, two pages), best of {a.repeat} "
          "interleaved, fresh process each:")
    for f in ("png", "png,pdf,svg"):
        s, full = best[("small", f)], best[("full", f)]
        print(f"  {f:12s} whole figure {full['cpu']:5.2f} s CPU, +{full['rss_mb']:4.0f} MB peak; "
              f"heat maps add {full['cpu'] - s['cpu']:5.2f} s, "
              f"{full['rss_mb'] - s['rss_mb']:+4.0f} MB   (target <= 1 s, <= 50 MB)")
    print(f"after: {load()}")


if __name__ == "__main__":
    main()
