"""``sbcontrol sweep``: many closed-loop runs of one example (robustness studies).

A sweep is the Cartesian product of its grid axes (``--grid NAME=START:STOP:COUNT`` for a
parameter of plant and controller alike, ``--plant-grid`` for a physical parameter of the
plant only), times ``--samples`` seeded random plant perturbations (``--plant-random
NAME=REL``: the controller's value times 1 + U(-REL, REL); the same draws at every grid
point).  Every run is one :func:`run_one` call — exactly what ``sbcontrol run`` computes
for the same parameters — done by an engine:

- :class:`LocalEngine`: local worker processes (:class:`concurrent.futures.ProcessPoolExecutor`,
  forked after the parent built the kernels, compiled the JIT functions and built the FMUs
  once); a worker that dies costs only the run it was doing (status error);
- :class:`DaskEngine`: the runs go to an existing Dask distributed cluster (``--scheduler``).

Output folder: ``sweep.csv`` (one row per run, written as the runs end, so an interrupted
sweep resumes where it stopped: rows present are skipped), ``sweep.parquet`` if pyarrow
imports, ``sweep.json`` (the plan and the fixed parameter sets), ``sweep.png`` (the error
against one parameter, a heat map for two, unstable runs shaded) and, with ``--keep-runs``,
``runs/NNNN/`` with each run's result.csv and summary.json.

Status of a run: ``ok``; ``diverged`` (the loop's state grew, see
:func:`sbcontrol.results.assess`, or the loop stopped with diverging rows); ``rejected``
(its parameters are invalid: nothing simulated); ``error`` (anything else, e.g. a worker
that died), each with a one-line reason.
"""
from __future__ import annotations

import csv
import itertools
import json
import math
import os
import sys
import time
from pathlib import Path

__all__ = ["Axis", "plan_runs", "run_one", "error_diagnostic", "LocalEngine", "DaskEngine",
           "run_sweep", "sweep_command", "read_table", "COLUMNS"]

# --grid NAME for these sweeps a setting of the loop (sample period, sensor resolution)
SETTINGS = ("dt", "M")
# result columns of a row, after "run", ["sample"] and the swept parameter columns
COLUMNS = ("status", "reason", "final_error", "peak_error", "final_x_inf", "max_abs_u",
           "wall_time_s")
_EXIT_INTERRUPTED = 130


class Axis:
    """One swept parameter: ``column`` (``NAME`` or ``plant.NAME``), its values or the
    relative amplitude ``rel`` of a random plant perturbation."""

    def __init__(self, name, plant, values=None, rel=None):
        self.name, self.plant, self.values, self.rel = name, bool(plant), values, rel
        self.column = f"plant.{name}" if plant else name

    def describe(self):
        return ({"column": self.column, "values": list(self.values)} if self.rel is None
                else {"column": self.column, "relative": self.rel})


def _number(text, what):
    from sbcontrol_core.base import SbcontrolError
    try:
        value = float(text)
    except ValueError:
        raise SbcontrolError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SbcontrolError(f"{what}: {text!r} is not finite")
    return value


def parse_axis(item, option, example):
    """``NAME=START:STOP:COUNT`` or ``NAME=v1,v2,..`` (grids), ``NAME=REL`` (random)."""
    from sbcontrol_core.base import SbcontrolError
    name, sep, spec = item.partition("=")
    name = name.strip()
    if not sep or not name or not spec.strip():
        form = "NAME=REL" if option == "--plant-random" else "NAME=START:STOP:COUNT"
        raise SbcontrolError(f"{option} expects {form}, got {item!r}")
    if name in SETTINGS:                      # the loop's sample period / sensor resolution
        if option != "--grid":
            raise SbcontrolError(f"{option} {name}: {name} is a setting of the loop, not a "
                                 f"plant parameter: sweep it with --grid")
        return Axis(name, False, values=_grid_values(spec, f"{option} {name}"))
    par = example.parameter(name)             # unknown name: lists the known ones
    if par.size:
        raise SbcontrolError(f"{option} {name}: a vector parameter cannot be swept "
                             f"(fix it with --set)")
    plant = option != "--grid"
    if plant and not par.may_differ:
        from sbcontrol_core.examples import plant_parameters
        plant_parameters(example, {}, {name: par.default})       # raises: one line
    if option == "--plant-random":
        rel = _number(spec, f"{option} {name}")
        if rel <= 0 or par.integer:
            raise SbcontrolError(f"{option} {name}: needs REL > 0 and a real-valued "
                                 f"parameter, got {spec!r}")
        return Axis(name, True, rel=rel)
    return Axis(name, plant, values=_grid_values(spec, f"{option} {name}"))


def _grid_values(spec, what):
    """START:STOP:COUNT (equally spaced) or v1,v2,.. -> list of float."""
    import numpy as np

    from sbcontrol_core.base import SbcontrolError
    parts = spec.split(":")
    if len(parts) == 3:
        start, stop = (_number(p, what) for p in parts[:2])
        count = _number(parts[2], f"{what} COUNT")
        if count < 1 or count != int(count):
            raise SbcontrolError(f"{what}: COUNT must be a positive integer, "
                                 f"got {parts[2]!r}")
        # 12 significant digits: 0.6:1.4:5 gives 0.8, not linspace's 0.7999999999999999
        values = [float(f"{v:.12g}") for v in np.linspace(start, stop, int(count))]
    elif len(parts) == 1:
        values = [_number(p, what) for p in spec.split(",")]
    else:
        raise SbcontrolError(f"{what}: {spec!r} is not START:STOP:COUNT or a "
                             f"comma-separated list")
    return values


def plan_runs(axes, samples=0, seed=0):
    """[(sample or None, {column: value})] of every run, in table order.

    Grid axes vary in the order given (the last fastest); each grid point is repeated for
    the ``samples`` random draws (one uniform draw per random axis and sample from
    ``numpy.random.default_rng(seed)``; the value is filled in by :func:`_task_parameters`
    as a relative factor ``1 + rel * U(-1, 1)``).
    """
    import numpy as np
    grids = [a for a in axes if a.rel is None]
    randoms = [a for a in axes if a.rel is not None]
    draws = np.random.default_rng(seed).uniform(-1.0, 1.0, (samples, len(randoms))) \
        if randoms else None
    runs = []
    for point in itertools.product(*[a.values for a in grids]):
        cols = {a.column: v for a, v in zip(grids, point)}
        if draws is None:
            runs.append((None, cols))
            continue
        for s in range(samples):
            runs.append((s, dict(cols, **{f"~{a.column}": 1.0 + a.rel * float(draws[s, j])
                                          for j, a in enumerate(randoms)})))
    return runs


def _task_parameters(example, base_set, base_plant, cols):
    """(controller overrides, plant overrides, table columns) of one planned run."""
    from sbcontrol_core.examples import resolve_parameters
    params, plant = dict(base_set), dict(base_plant)
    for col, v in cols.items():
        if not col.startswith(("plant.", "~")) and col not in SETTINGS:
            params[col] = v
    for col, v in cols.items():
        if col.startswith("plant."):
            plant[col[6:]] = v
    values = None
    table = {c: v for c, v in cols.items() if not c.startswith("~")}
    for col, factor in cols.items():
        if col.startswith("~"):
            name = col[7:]
            if values is None:
                values = resolve_parameters(example, params)
            nominal = plant.get(name, values[name])
            plant[name] = float(nominal) * factor
            table[col[1:]] = plant[name]
    return params, plant, table


def error_diagnostic(example):
    """(label, names) of the example's own error diagnostic (:func:`results.headline_error`):
    the per-sample error of a run is the largest |column| of ``names`` (e.g. ``varpi``,
    ``e_y``, ``inv[1..n]``); names () -> the PDE state's sup-norm x_inf."""
    from .results import headline_error
    return headline_error(example, example.diagnostic_names)


def _error_series(result, names):
    import numpy as np
    if not names:
        return np.abs(result.x_inf)
    return np.max(np.abs(np.column_stack([result.diagnostics[n] for n in names])), axis=1)


def _one_line(text):
    return " ".join(str(text).split())[:300]


def run_one(task):
    """One run of a sweep (engine side; never raises): the row's result columns.

    ``task``: dict with example, module, params, plant_params, t_end, dt, M, fmu,
    fmu_dir, keep_dir, error_names.
    """
    nan = float("nan")
    row = {"status": "error", "reason": "", "final_error": nan, "peak_error": nan,
           "final_x_inf": nan, "max_abs_u": nan}
    t0 = time.perf_counter()
    try:
        row.update(_simulate(task))
    except Exception as exc:              # noqa: BLE001 - one row, never the table
        from sbcontrol_core.base import SbcontrolError
        row["status"] = "rejected" if isinstance(exc, SbcontrolError) else "error"
        row["reason"] = _one_line(exc if isinstance(exc, SbcontrolError)
                                  else f"{type(exc).__name__}: {exc}")
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def _simulate(task):
    import numpy as np

    from sbcontrol_core.examples import get_example
    from sbcontrol_core.loop import ClosedLoopAborted, ClosedLoopDiverged

    from .results import summary, write_results
    example = get_example(task["example"], module=task.get("module") or None)
    kw = dict(t_end=task["t_end"], dt=task["dt"], M=task["M"], params=task["params"],
              plant_params=task["plant_params"])
    stopped, diverged = None, False
    try:
        if task["fmu"]:
            from .cosim import run_fmu_closed_loop
            result = run_fmu_closed_loop(example, fmu_dir=task["fmu_dir"], **kw)
        else:
            from sbcontrol_core.loop import run_closed_loop
            result = run_closed_loop(example, **kw)
    except ClosedLoopAborted as exc:
        result, stopped = exc.result, str(exc)
        diverged = isinstance(exc, ClosedLoopDiverged)      # stopped at the loop's bound
        if result.time.size == 0:
            return {"status": "error", "reason": _one_line(stopped)}
    if task.get("keep_dir"):
        info = write_results(result, task["keep_dir"], plot=False, stopped=stopped)
    else:
        info = summary(result, stopped)
    status, reason = info["status"], info["status_message"]
    if diverged:
        status, reason = "diverged", stopped
    elif status == "stopped":           # stopped mid-run: diverged if its rows say so
        from .results import assess, w_reference
        grown, _ = assess(result, w_reference(result))
        status, reason = ("diverged" if grown == "diverged" else "error"), stopped
    err = _error_series(result, task["error_names"])
    finite = err[np.isfinite(err)]
    return {"status": status, "reason": _one_line(reason),
            "final_error": float(err[-1]),
            "peak_error": float(finite.max()) if finite.size == err.size else float("inf"),
            "final_x_inf": float(result.x_inf[-1]),
            "max_abs_u": float(np.max(np.abs(result.u))) if result.u.size else float("nan")}


# ------------------------------------------------------------------------- engines
def _warm_up(task):
    """Build the plant and the controller of ``task`` once (no loop): solves or loads the
    kernels into their caches and compiles the JIT functions, so that forked workers
    inherit them and the others find them on disk."""
    from sbcontrol_core.examples import get_example, plant_parameters, resolve_parameters
    from sbcontrol_core.loop import with_hold_span
    example = get_example(task["example"], module=task.get("module") or None)
    try:
        values = with_hold_span(example, resolve_parameters(example, task["params"]),
                                task["params"], task["dt"])
        example.make_controller(values, task["M"])
        example.make_plant(plant_parameters(example, values, task["plant_params"]))
    except Exception:                        # noqa: BLE001 - that run reports it
        pass


def _init_worker(example, module):
    """Worker start: Ctrl-C is the parent's (it cancels the sweep), the example imported."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from sbcontrol_core.examples import get_example
    get_example(example, module=module or None)


class LocalEngine:
    """Runs on ``workers`` local processes (forked where the platform allows, so that they
    share what the parent built).  At most ``workers`` runs are in flight, so when a worker
    dies the runs that may have killed it are known: each is repeated alone in a fresh
    one-worker pool, and the one that kills that too gets status error."""

    def __init__(self, workers=None):
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.name = f"{self.workers} local worker process" + ("es" if self.workers > 1 else "")

    def _pool(self, n, first):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else None)
        return ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker,
                                   initargs=(first["example"], first.get("module")))

    @staticmethod
    def _kill(pool):
        for p in list((getattr(pool, "_processes", None) or {}).values()):
            p.terminate()
        pool.shutdown(wait=True, cancel_futures=True)

    def run(self, tasks, done):
        """Call ``done(task, row)`` for every task as its run ends."""
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool
        if not tasks:
            return
        pending = list(reversed(tasks))
        pool = self._pool(self.workers, tasks[0])
        running = {}
        try:
            while pending or running:
                broken, lost = [], False
                try:
                    while pending and len(running) < self.workers:
                        task = pending.pop()
                        running[pool.submit(run_one, task)] = task
                except BrokenProcessPool:    # a worker died after the last wait returned
                    pending.append(task)     # (not submitted: it did not kill it)
                    lost = True
                if not lost:
                    finished, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        task = running.pop(fut)
                        try:
                            done(task, fut.result())
                        except BrokenProcessPool:
                            broken.append(task)
                if broken or lost:           # the pool is gone: every running run with it
                    broken += list(running.values())
                    running.clear()
                    self._kill(pool)
                    for task in broken:
                        done(task, self._alone(task))
                    pool = self._pool(self.workers, tasks[0])
        finally:
            self._kill(pool)

    def _alone(self, task):
        """``task`` in a pool of its own: its row, or status error if it kills the worker."""
        from concurrent.futures.process import BrokenProcessPool
        pool = self._pool(1, task)
        try:
            return pool.submit(run_one, task).result()
        except BrokenProcessPool:
            return {"status": "error", "reason": "the worker process died during this run",
                    "wall_time_s": float("nan")}
        finally:
            self._kill(pool)


class DaskEngine:
    """Sends the runs to the Dask distributed scheduler at ``address`` (or a ``Client``).

    The workers need sbcontrol installed and, with ``--fmu``, the FMU folder on a shared
    file system.  A run whose worker dies is retried by Dask on another worker; when it
    kills workers repeatedly (``KilledWorker``) it gets status error, the others go on.
    """

    def __init__(self, address):
        from sbcontrol_core.base import SbcontrolError
        try:
            from distributed import Client
        except ImportError:
            raise SbcontrolError("--scheduler needs dask.distributed: "
                                 "pip install \"sbcontrol[cluster]\"") from None
        self._own = not isinstance(address, Client)
        try:
            self.client = Client(address) if self._own else address
        except Exception as exc:         # noqa: BLE001 - unreachable, refused, bad address
            raise SbcontrolError(f"--scheduler {address}: cannot connect "
                                 f"({_one_line(f'{type(exc).__name__}: {exc}')})") from None
        self.name = f"Dask scheduler {self.client.scheduler.address}"

    def run(self, tasks, done):
        from distributed import as_completed
        if not tasks:
            return
        self.client.run(_warm_up, tasks[0])           # once per worker, not per run
        futures = {self.client.submit(run_one, t, pure=False): t for t in tasks}
        try:
            for fut in as_completed(list(futures)):
                task = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:     # noqa: BLE001 - KilledWorker, lost worker
                    row = {"status": "error", "wall_time_s": float("nan"),
                           "reason": _one_line(f"{type(exc).__name__}: {exc}")}
                done(task, row)
        finally:
            self.client.cancel(list(futures))
            if self._own:
                self.client.close()


# --------------------------------------------------------------------------- table
def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else str(v)


def read_table(path):
    """Rows of a ``sweep.csv`` as dicts (numbers as float, ``run`` and ``sample`` as int);
    a row cut short by an interruption is left out."""
    import io
    text = Path(path).read_text()
    if not text.endswith("\n"):                 # the last row was cut mid-write
        text = text[:text.rfind("\n") + 1]
    rows = []
    reader = csv.reader(io.StringIO(text, newline=""))
    header = next(reader, None)
    if not header:
        return [], []
    for rec in reader:
        if len(rec) != len(header) or not rec[-1]:
            continue
        row = {}
        for k, v in zip(header, rec):
            if k in ("run", "sample"):
                row[k] = int(v) if v else None
            elif k in ("status", "reason"):
                row[k] = v
            else:
                row[k] = float(v)
        rows.append(row)
    return header, rows


class _Table:
    """sweep.csv, appended row by row (flushed), rewritten in run order at the end."""

    def __init__(self, path, header):
        self.path, self.header = Path(path), list(header)
        self.rows = {}

    def load(self, planned):
        """Keep the rows of an earlier, interrupted sweep that match the plan."""
        from sbcontrol_core.base import SbcontrolError
        if not self.path.exists():
            return
        header, rows = read_table(self.path)
        if header and header != self.header:
            raise SbcontrolError(f"{self.path}: its columns {header} are not this sweep's "
                                 f"{self.header}; use another --out")
        for row in rows:
            want = planned.get(row["run"])
            if want is None or any(row[c] != v for c, v in want.items()):
                raise SbcontrolError(f"{self.path}: run {row['run']} is not this sweep's "
                                     f"(other parameters); use another --out")
            self.rows[row["run"]] = row
        self.rewrite()

    def rewrite(self):
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.header)
            for k in sorted(self.rows):
                w.writerow([_fmt(self.rows[k].get(c)) for c in self.header])
        os.replace(tmp, self.path)

    def append(self, row):
        self.rows[row["run"]] = row
        with open(self.path, "a", newline="") as fh:
            csv.writer(fh).writerow([_fmt(row.get(c)) for c in self.header])
            fh.flush()


def _write_parquet(path, header, rows):
    """``path`` (sweep.parquet) with the table's columns and types, when pyarrow imports
    (not a dependency: else nothing, None)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    types = {"run": pa.int64(), "sample": pa.int64(), "status": pa.string(),
             "reason": pa.string()}
    table = pa.table({c: pa.array([r.get(c) for r in rows], type=types.get(c, pa.float64()))
                      for c in header})
    pq.write_table(table, str(path))
    return Path(path)


# ---------------------------------------------------------------------------- figure
def plot_sweep(rows, columns, error_label, path, nominal=None, title="sweep"):
    """sweep.png: final (and peak) error against one swept column, a heat map of the
    final error over two grid columns; runs that are not ok are shaded red (the stable
    region is what stays white/coloured); ``nominal``: {column: the controller's value}
    of plant-only columns (a dotted line: the model the controller assumes).  Returns {"path", "kind", "shaded": runs
    shaded} (None without rows or swept columns)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    if not rows or not columns:
        return None
    ok = np.array([r["status"] == "ok" for r in rows])
    final = np.array([r["final_error"] for r in rows], dtype=float)
    peak = np.array([r["peak_error"] for r in rows], dtype=float)
    xs = {c: np.array([r[c] for r in rows], dtype=float) for c in columns}
    counts = {s: sum(r["status"] == s for r in rows)
              for s in ("ok", "diverged", "rejected", "error")}
    counts_text = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    fig, ax = plt.subplots(figsize=(7.0, 4.6), constrained_layout=True)
    grid2 = (len(columns) == 2 and
             len(set(zip(xs[columns[0]], xs[columns[1]]))) == len(rows) ==
             len(set(xs[columns[0]])) * len(set(xs[columns[1]])))
    if grid2:                                     # heat map over the two grid columns
        a, b = (np.unique(xs[c]) for c in columns)
        Z = np.full((b.size, a.size), np.nan)
        bad = np.zeros_like(Z, dtype=bool)
        for i, r in enumerate(rows):
            ia, ib = np.searchsorted(a, xs[columns[0]][i]), np.searchsorted(b, xs[columns[1]][i])
            Z[ib, ia] = np.log10(final[i]) if ok[i] and final[i] > 0 else np.nan
            bad[ib, ia] = not ok[i]
        mesh = ax.pcolormesh(a, b, Z, shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=f"log10 |{error_label}(T)|")
        if bad.any():
            ax.pcolormesh(a, b, np.where(bad, 1.0, np.nan), shading="nearest",
                          cmap=matplotlib.colors.ListedColormap(["tab:red"]), alpha=0.55)
            ax.plot([], [], "s", color="tab:red", alpha=0.55, label="not ok (diverged, ...)")
        for col, line in zip(columns, (ax.axvline, ax.axhline)):
            if col in (nominal or {}):
                line(nominal[col], color="white", ls=":", lw=1.2)
                ax.plot([], [], ":", color="0.3", label=f"controller's model: {col[6:]} = "
                                                         f"{nominal[col]:g}")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
        ax.set_xlabel(columns[0])
        ax.set_ylabel(columns[1])
        info = {"kind": "heat map", "shaded": int(bad.sum())}
    else:                                         # error against the first column
        x = xs[columns[0]]
        order = np.argsort(x, kind="stable")
        x, o, f, p = x[order], ok[order], final[order], peak[order]
        pos = lambda v: np.where(o & (v > 0) & np.isfinite(v), v, np.nan)  # noqa: E731
        ax.semilogy(x, pos(f), "o-" if len(columns) == 1 else "o", ms=4,
                    label=f"|{error_label}(T)| (final)")
        ax.semilogy(x, pos(p), "^--" if len(columns) == 1 else "^", ms=4, alpha=0.6,
                    label=f"max |{error_label}(t)| (peak)")
        if (~o).any():                            # shade around each run that is not ok
            edges = np.concatenate([[x[0]], (x[1:] + x[:-1]) / 2, [x[-1]]]) if x.size > 1 \
                else np.array([x[0] - 0.5, x[0] + 0.5])
            for i in np.flatnonzero(~o):
                ax.axvspan(edges[i], edges[i + 1], color="tab:red", alpha=0.2, lw=0)
            ax.axvspan(np.nan, np.nan, color="tab:red", alpha=0.2, label="not ok (unstable)")
        if columns[0] in (nominal or {}):
            ax.axvline(nominal[columns[0]], color="0.3", ls=":", lw=1,
                       label=f"controller's model: {columns[0][6:]} = {nominal[columns[0]]:g}")
        ax.set_xlabel(columns[0] + (f" (other swept: {', '.join(columns[1:])})"
                                    if len(columns) > 1 else ""))
        ax.set_ylabel(f"|{error_label}|")
        ax.legend(fontsize=8)
        info = {"kind": f"error against {columns[0]}", "shaded": int((~o).sum())}
    import textwrap                          # a long title wraps instead of leaving the page
    text = ax.set_title(textwrap.fill(f"{title}: {counts_text}", 90), fontsize=10)
    fig.savefig(path, dpi=110)
    box, page = text.get_window_extent(), fig.bbox
    info["title_inside"] = bool(box.x0 >= page.x0 and box.x1 <= page.x1 and box.y1 <= page.y1)
    plt.close(fig)
    return dict(info, path=path)


# -------------------------------------------------------------------------- command
def _tasks(example, axes, samples, seed, params, plant_params, t_end, dt, M, fmu,
           error_names, keep_root):
    """(sweep.csv header, [task of :func:`run_one` with its table ``key``]) in run order."""
    randoms = [a for a in axes if a.rel is not None]
    header = (["run"] + (["sample"] if randoms else []) + [a.column for a in axes]
              + list(COLUMNS))
    tasks = []
    for i, (s, cols) in enumerate(plan_runs(axes, samples, seed)):
        p, pp, table = _task_parameters(example, params, plant_params, cols)
        tasks.append({"run": i, "key": {"run": i, **({"sample": s} if randoms else {}), **table},
                      "example": example.name, "module": example.module, "params": p,
                      "plant_params": pp, "t_end": t_end, "dt": float(cols.get("dt", dt)),
                      "M": cols.get("M", M), "fmu": bool(fmu), "fmu_dir": None,
                      "keep_dir": str(Path(keep_root) / "runs" / f"{i:04d}") if keep_root
                      else None, "error_names": error_names})
    return header, tasks


def _rejected(example, task, table):
    """True (and its row in ``table``) when the parameters or settings of ``task`` are
    invalid: such a run is not simulated."""
    from sbcontrol_core.base import SbcontrolError
    from sbcontrol_core.examples import plant_parameters, resolve_parameters
    from sbcontrol_core.loop import sample_count

    from .cli import M_MAX
    try:
        if task["M"] != int(task["M"]) or not 2 <= task["M"] <= M_MAX:
            raise SbcontrolError(f"M = {task['M']:g}: must be an integer between 2 "
                                 f"and {M_MAX}")
        task["M"] = int(task["M"])
        sample_count(task["t_end"], task["dt"])
        values = resolve_parameters(example, task["params"])
        plant_parameters(example, values, task["plant_params"])
    except SbcontrolError as exc:
        table.append({**task["key"], "status": "rejected", "reason": _one_line(exc),
                      **{c: float("nan") for c in COLUMNS[2:]}})
        return True
    return False


def _build_fmus(example, tasks, fmu_dir):
    """Build (if missing or stale) the FMUs of every M of ``tasks`` once, before the runs,
    and point the tasks to them."""
    from .cli import resolve_fmu_dir
    from .cosim import ensure_fmus
    folders = {}
    for task in tasks:
        if task["M"] not in folders:
            folders[task["M"]], _ = resolve_fmu_dir(example, task["M"], fmu_dir, False)
            ensure_fmus(example, task["M"], folders[task["M"]])
        task["fmu_dir"] = str(folders[task["M"]])


def run_sweep(example, out, axes=(), samples=0, seed=0, params=None, plant_params=None,
              t_end=None, dt=None, M=None, fmu=False, fmu_dir=None, engine=None,
              keep_runs=False, plot=True, progress=True):
    """Run (or resume) a sweep of ``example`` into folder ``out``; returns a summary dict.

    ``axes``: :class:`Axis` list; ``params`` / ``plant_params``: fixed overrides of every
    run; ``engine``: :class:`LocalEngine` (default) or :class:`DaskEngine`.  Raises
    SbcontrolError for a bad sweep (nothing run) and KeyboardInterrupt after keeping the
    rows finished so far.
    """
    from sbcontrol_core.base import SbcontrolError
    from sbcontrol_core.examples import plant_parameters, resolve_parameters
    from sbcontrol_core.loop import sample_count
    params, plant_params = dict(params or {}), dict(plant_params or {})
    for a in axes:
        if {"dt": dt, "M": M}.get(a.name) is not None:
            raise SbcontrolError(f"{a.name} is both swept and fixed (--{a.name})")
    t_end = example.t_end if t_end is None else float(t_end)
    dt = example.dt if dt is None else float(dt)
    M = example.M if M is None else int(M)
    sample_count(t_end, dt)
    base = resolve_parameters(example, params)
    plant_parameters(example, base, plant_params)
    columns = [a.column for a in axes]
    if len(set(columns)) != len(columns):
        raise SbcontrolError(f"a parameter is swept twice: {columns}")
    for a in axes:
        if a.name in (plant_params if a.plant else params):
            raise SbcontrolError(f"{a.column} is both swept and fixed (--set/--plant-set)")
    randoms = [a for a in axes if a.rel is not None]
    if randoms and samples < 1:
        raise SbcontrolError("--plant-random needs --samples N >= 1")
    if samples and not randoms:
        raise SbcontrolError("--samples needs --plant-random")
    label, error_names = error_diagnostic(example)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan = {"example": example.name, "t_end": t_end, "dt": dt, "M": M,
            "mode": "fmu" if fmu else "in-process", "set": _json(params),
            "plant_set": _json(plant_params), "axes": [a.describe() for a in axes],
            "samples": int(samples), "seed": int(seed), "error": label,
            "error_columns": list(error_names)}
    meta_path = out / "sweep.json"
    if meta_path.exists() and (out / "sweep.csv").exists():
        old = json.loads(meta_path.read_text()).get("plan")
        if old != _json(plan):
            raise SbcontrolError(f"{out} holds another sweep ({meta_path}); use another "
                                 f"--out or remove it")
    header, tasks = _tasks(example, axes, samples, seed, params, plant_params, t_end, dt, M,
                           fmu, error_names, out if keep_runs else None)
    table = _Table(out / "sweep.csv", header)
    table.load({t["run"]: t["key"] for t in tasks})
    meta = {"plan": _json(plan), "controller_parameters": _json(base),
            "plant_parameters": _json(plant_parameters(example, base, plant_params)),
            "runs": len(tasks)}
    meta_path.write_text(json.dumps(meta, indent=2))
    todo = [t for t in tasks if t["run"] not in table.rows]
    skipped = len(tasks) - len(todo)
    engine = engine or LocalEngine()
    for task in [t for t in todo if _rejected(example, t, table)]:
        todo.remove(task)
    if fmu:
        _build_fmus(example, todo, fmu_dir)
    if todo and isinstance(engine, LocalEngine):
        _warm_up(todo[0])                      # kernels, JIT, once before the fork
    bar = None
    if progress and todo:
        from tqdm import tqdm
        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=example.name,
                   unit="run", disable=None, file=sys.stderr, leave=False)

    def done(task, row):
        table.append({**task["key"], **{c: row.get(c) for c in COLUMNS}})
        if bar is not None:
            bar.update(1)
    t0 = time.perf_counter()
    try:
        engine.run(todo, done)
    finally:
        if bar is not None:
            bar.close()
        table.rewrite()
    wall = time.perf_counter() - t0
    ordered = [table.rows[k] for k in sorted(table.rows)]
    parquet = _write_parquet(out / "sweep.parquet", header, ordered)
    figure = None
    if plot:
        nominal = {a.column: base[a.name] for a in axes
                   if a.plant and a.name not in params and a.name not in columns}
        title = (f"{example.name} sweep ({plan['mode']}, t_end = {t_end:g} s, dt = {dt:g} s, "
                 f"M = {M})")
        figure = (plot_sweep(ordered, columns, label, out / "sweep.png", nominal, title)
                  or {}).get("path")
    counts = {s: sum(r["status"] == s for r in ordered)
              for s in ("ok", "diverged", "rejected", "error")}
    meta.update({"engine": engine.name, "ran": len(todo), "skipped": skipped,
                 "wall_time_s": wall, "counts": counts})
    meta_path.write_text(json.dumps(meta, indent=2))
    return {"rows": ordered, "csv": table.path, "parquet": parquet, "figure": figure,
            "counts": counts, "ran": len(todo), "skipped": skipped,
            "wall_time_s": wall, "engine": engine.name}


def _json(obj):
    return json.loads(json.dumps(obj, default=lambda v: list(v) if isinstance(v, tuple)
                                 else float(v)))


def sweep_command(args):
    """``sbcontrol sweep`` (parsed ``args``); returns the exit status."""
    from sbcontrol_core.base import SbcontrolError
    from sbcontrol_core.examples import get_example

    from .cli import parse_set
    example = get_example(args.example)
    axes = ([parse_axis(i, "--grid", example) for i in args.grid or ()]
            + [parse_axis(i, "--plant-grid", example) for i in args.plant_grid or ()]
            + [parse_axis(i, "--plant-random", example) for i in args.plant_random or ()])
    if not axes:
        raise SbcontrolError("nothing to sweep: give --grid, --plant-grid or --plant-random")
    randoms = any(a.rel is not None for a in axes)
    samples = args.samples if args.samples is not None else (10 if randoms else 0)
    if args.fmu_dir is not None and not args.fmu:
        raise SbcontrolError("--fmu-dir needs --fmu")
    if args.workers is not None and args.workers < 1:
        raise SbcontrolError(f"--workers {args.workers}: must be >= 1")
    if args.scheduler and args.workers is not None:
        raise SbcontrolError("--workers is for local processes; a --scheduler cluster has "
                             "its own workers")
    engine = DaskEngine(args.scheduler) if args.scheduler else LocalEngine(args.workers)
    try:
        info = run_sweep(example, args.out, axes, samples=samples, seed=args.seed,
                         params=parse_set(args.set, example),
                         plant_params=parse_set(args.plant_set, example, "--plant-set"),
                         t_end=args.t_end, dt=args.dt, M=args.M, fmu=args.fmu,
                         fmu_dir=args.fmu_dir, engine=engine, keep_runs=args.keep_runs,
                         plot=not args.no_plot)
    except KeyboardInterrupt:
        print(f"sbcontrol: sweep interrupted; the finished runs are in "
              f"{Path(args.out) / 'sweep.csv'}: run the same command again to resume",
              file=sys.stderr)
        return _EXIT_INTERRUPTED
    counts = ", ".join(f"{n} {s}" for s, n in info["counts"].items() if n)
    files = [info["csv"]] + [p for p in (info["parquet"], info["figure"]) if p]
    skipped = f", {info['skipped']} already done" if info["skipped"] else ""
    print(f"{example.name} sweep: {len(info['rows'])} runs ({counts}); ran {info['ran']}"
          f"{skipped} in {info['wall_time_s']:.1f} s on {info['engine']} -> "
          f"{', '.join(str(p) for p in files)}", flush=True)
    return 0
