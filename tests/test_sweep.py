"""sbcontrol sweep (issue 19, items 2-3): rows equal single runs, resume, diverged and
rejected runs as rows, a dying worker costs one row, the Dask engine equals the local one."""
import json
import os
from dataclasses import replace

import numpy as np
import pytest

from sbcontrol import sweep
from sbcontrol.cli import main
from sbcontrol.results import read_csv
from sbcontrol_core.examples import get_example, register

EX = "csl2024"
T_END = "0.1"


def _rows(out):
    return sweep.read_table(out / "sweep.csv")[1]


def _without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


def test_three_point_sweep_rows_equal_three_single_runs(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", EX, "--grid", "k0=4:8:3", "--plant-set", "r=22", "--t-end", T_END,
                 "--workers", "2", "--out", str(out)]) == 0
    assert "3 runs (3 ok)" in capsys.readouterr().out
    rows = _rows(out)
    assert [r["k0"] for r in rows] == [4.0, 6.0, 8.0] and [r["run"] for r in rows] == [0, 1, 2]
    for row in rows:
        single = tmp_path / f"run{row['run']}"
        assert main(["run", EX, "--set", f"k0={row['k0']!r}", "--plant-set", "r=22",
                     "--t-end", T_END, "--out", str(single), "--no-plot"]) == 0
        cols = read_csv(single / "result.csv")
        info = json.loads((single / "summary.json").read_text())
        varpi = np.abs(cols["varpi"])          # csl2024's own error diagnostic
        assert row["status"] == info["status"] == "ok"
        for got, want in ((row["final_error"], varpi[-1]), (row["peak_error"], varpi.max()),
                          (row["final_x_inf"], info["final_x_inf"]),
                          (row["max_abs_u"], info["max_abs_u"])):
            assert abs(got - want) <= 1e-12 * max(1.0, abs(want)), (row, got, want)
        assert row["wall_time_s"] > 0
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["controller_parameters"]["r"] == 20.0 and meta["plant_parameters"]["r"] == 22.0
    assert meta["plan"]["error"] == "varpi" and meta["counts"]["ok"] == 3
    assert (out / "sweep.png").stat().st_size > 0
    assert not (out / "runs").exists()                 # per-run folders only with --keep-runs


class _InterruptAfter(sweep.LocalEngine):
    """The local engine, with a Ctrl-C after ``n`` finished runs."""

    def __init__(self, n, workers=1):
        super().__init__(workers)
        self.n = n

    def run(self, tasks, done):
        count = [0]

        def counting(task, row):
            done(task, row)
            count[0] += 1
            if count[0] == self.n:
                raise KeyboardInterrupt
        super().run(tasks, counting)


def test_interrupted_sweep_resumes_to_the_same_table(tmp_path):
    ex = get_example(EX)
    axes = [sweep.parse_axis("k0=5:7:2", "--grid", ex),
            sweep.parse_axis("r=0.1", "--plant-random", ex)]
    kw = dict(axes=axes, samples=2, seed=3, t_end=0.05, progress=False, plot=False)
    full = sweep.run_sweep(ex, tmp_path / "full", engine=sweep.LocalEngine(2), **kw)
    assert full["ran"] == 4 and full["counts"]["ok"] == 4
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(ex, tmp_path / "cut", engine=_InterruptAfter(2), **kw)
    cut = tmp_path / "cut" / "sweep.csv"
    assert len(_rows(tmp_path / "cut")) == 2
    with open(cut, "a") as fh:                         # a row cut short by a hard kill
        fh.write("3,1,7.0,21.3,ok,,0.0")
    again = sweep.run_sweep(ex, tmp_path / "cut", engine=sweep.LocalEngine(2), **kw)
    assert again["ran"] == 2 and again["skipped"] == 2
    assert _without_wall(_rows(tmp_path / "cut")) == _without_wall(_rows(tmp_path / "full"))
    # the random plant values: r * (1 + 0.1 U(-1, 1)), the same draws at both k0
    rs = [r["plant.r"] for r in full["rows"]]
    assert rs[:2] == rs[2:] and all(18.0 <= v <= 22.0 for v in rs) and rs[0] != rs[1]
    # another sweep into the same folder is refused, nothing overwritten
    from sbcontrol_core.base import SbcontrolError
    with pytest.raises(SbcontrolError, match="holds another sweep"):
        sweep.run_sweep(ex, tmp_path / "cut", **dict(kw, seed=4))


def test_diverging_and_rejected_runs_are_rows(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", EX, "--grid", "k0=-6,6", "--t-end", "2", "--workers", "2",
                 "--out", str(out), "--no-plot"]) == 0
    rows = _rows(out)
    assert [r["status"] for r in rows] == ["diverged", "ok"]
    # the loop stops at the first sample beyond its bound (issue 21) and says which signal
    assert "unstable: x_inf" in rows[0]["reason"] and rows[1]["reason"] == ""
    assert rows[0]["final_x_inf"] > 100 * rows[1]["final_x_inf"]
    capsys.readouterr()
    out = tmp_path / "r"
    assert main(["sweep", EX, "--grid", "n_fit=0,2.5,12", "--t-end", "0.02", "--workers", "1",
                 "--out", str(out), "--keep-runs"]) == 0
    rows = _rows(out)
    assert [r["status"] for r in rows] == ["rejected", "rejected", "ok"]
    assert "out of range" in rows[0]["reason"] and "integer" in rows[1]["reason"]
    assert np.isnan(rows[0]["final_error"]) and np.isfinite(rows[2]["final_error"])
    assert (out / "runs" / "0002" / "summary.json").exists()
    assert not (out / "runs" / "0000").exists()        # nothing simulated for a rejected run


def test_bad_sweeps_are_refused_in_one_line(tmp_path, capsys):
    for args, msg in ((["--plant-grid", "k0=1:2:3"], "k0 of csl2024 is not physical"),
                      (["--grid", "r=1:2"], "is not START:STOP:COUNT"),
                      (["--grid", "r=1:2:0"], "COUNT must be a positive integer"),
                      (["--plant-random", "w0=0.1"], "vector parameter cannot be swept"),
                      (["--plant-random", "r=0.1", "--samples", "0"], "--samples N >= 1"),
                      (["--grid", "k0=1,2", "--set", "k0=3"], "both swept and fixed"),
                      ([], "nothing to sweep")):
        assert main(["sweep", EX, "--out", str(tmp_path / "x"), *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and msg in err, (args, err)


def _crashing_plant(p):
    if p["r"] == 21.0:
        os._exit(7)                              # a worker that dies (segfault, OOM kill)
    return get_example(EX).make_plant(p)


CRASH = register(replace(get_example(EX), name="csl2024-crash-test",
                         make_plant=_crashing_plant), module=__name__)


def test_a_dying_worker_costs_only_its_run(tmp_path):
    axes = [sweep.parse_axis("r=19:23:5", "--plant-grid", CRASH)]
    info = sweep.run_sweep(CRASH, tmp_path, axes=axes, t_end=0.02, progress=False,
                           plot=False, engine=sweep.LocalEngine(2))
    assert [r["status"] for r in info["rows"]] == ["ok", "ok", "error", "ok", "ok"]
    assert "worker process died" in info["rows"][2]["reason"]
    assert [r["plant.r"] for r in info["rows"]] == [19.0, 20.0, 21.0, 22.0, 23.0]


def test_a_pool_found_broken_at_submit_loses_no_run(tmp_path, monkeypatch):
    """A worker can die after wait() returned a run that ended well: the next submit then
    raises BrokenProcessPool.  That run is not lost and the table stays whole."""
    from concurrent.futures.process import BrokenProcessPool
    make_pool, calls = sweep.LocalEngine._pool, []

    def pool(self, n, first):
        real = make_pool(self, n, first)
        submit = real.submit

        def flaky(fn, task):
            calls.append(task["run"])
            if len(calls) == 3:                        # the third submit finds it broken
                raise BrokenProcessPool("a child process terminated abruptly")
            return submit(fn, task)
        real.submit = flaky
        return real
    monkeypatch.setattr(sweep.LocalEngine, "_pool", pool)
    axes = [sweep.parse_axis("r=19:23:5", "--plant-grid", get_example(EX))]
    info = sweep.run_sweep(get_example(EX), tmp_path, axes=axes, t_end=0.02, progress=False,
                           plot=False, engine=sweep.LocalEngine(2))
    assert [r["status"] for r in info["rows"]] == ["ok"] * 5
    assert [r["plant.r"] for r in info["rows"]] == [19.0, 20.0, 21.0, 22.0, 23.0]
    assert len(calls) > 5                              # the lost submit was made again


def test_figures_shade_the_unstable_runs(tmp_path):
    rows = [{"a": a, "b": b, "status": "ok" if a + b < 3 else "diverged",
             "final_error": 10.0 ** (a - b), "peak_error": 10.0 ** a}
            for a in (0.0, 1.0, 2.0) for b in (0.0, 1.0)]
    two = sweep.plot_sweep(rows, ["a", "b"], "e", tmp_path / "two.png")
    assert two["kind"] == "heat map" and two["shaded"] == 1
    one = sweep.plot_sweep(rows[::2], ["a"], "e", tmp_path / "one.png")
    assert one["kind"] == "error against a" and one["shaded"] == 0
    one = sweep.plot_sweep(rows[1::2], ["a"], "e", tmp_path / "one.png")
    assert one["shaded"] == 1 and (tmp_path / "one.png").stat().st_size > 0
    long = ("automatica2023-regulation sweep (in-process, t_end = 8 s, dt = 0.002 s, M = 100, "
            "feedback=state)")                        # a real title, longer than the page
    for cols, part in ((["a"], rows[::2]), (["a", "b"], rows)):
        assert sweep.plot_sweep(part, cols, "e", tmp_path / "t.png", title=long)["title_inside"]


def test_dask_engine_equals_the_local_engine(tmp_path):
    distributed = pytest.importorskip("distributed")
    ex = get_example(EX)
    axes = [sweep.parse_axis("k0=4:8:3", "--grid", ex)]
    kw = dict(axes=axes, t_end=0.05, progress=False, plot=False)
    local = sweep.run_sweep(ex, tmp_path / "local", engine=sweep.LocalEngine(2), **kw)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dask = sweep.run_sweep(ex, tmp_path / "dask", engine=sweep.DaskEngine(client), **kw)
        assert dask["engine"].startswith("Dask scheduler")
    assert dask["ran"] == 3
    assert _without_wall(dask["rows"]) == _without_wall(local["rows"])


def test_fmu_sweep_equals_the_in_process_sweep(tmp_path):
    """--fmu: the FMUs are built once (before the runs) and every run agrees with the
    in-process one; the plant FMU gets the plant's own r."""
    from fmu_support import REAL, built, fmu_dir
    built(REAL, 30)
    args = ["sweep", EX, "--plant-grid", "r=18,22", "--t-end", "0.05", "--workers", "2",
            "--no-plot"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert main(args + ["--fmu", "--fmu-dir", str(fmu_dir(REAL, 30)),
                        "--out", str(tmp_path / "b")]) == 0
    a, b = _rows(tmp_path / "a"), _rows(tmp_path / "b")
    assert [r["status"] for r in b] == ["ok", "ok"] and a[0]["final_error"] != a[1]["final_error"]
    for ra, rb in zip(a, b):
        for col in ("final_error", "peak_error", "final_x_inf", "max_abs_u"):
            assert abs(ra[col] - rb[col]) <= 1e-9, (col, ra, rb)
    assert json.loads((tmp_path / "b" / "sweep.json").read_text())["plan"]["mode"] == "fmu"


def test_parquet_holds_the_csv_table(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    ex = get_example(EX)
    info = sweep.run_sweep(ex, tmp_path, [sweep.parse_axis("n_fit=0,12", "--grid", ex)],
                           t_end=0.02, progress=False, plot=False, engine=sweep.LocalEngine(1))
    assert info["parquet"] == tmp_path / "sweep.parquet"
    table = pq.read_table(info["parquet"]).to_pylist()
    header, rows = sweep.read_table(tmp_path / "sweep.csv")
    assert list(table[0]) == header and len(table) == len(rows) == 2
    for got, want in zip(table, rows):
        assert {k: v for k, v in got.items() if v == v} == \
            {k: v for k, v in want.items() if v == v}          # NaN (rejected run) aside


def test_sample_period_and_resolution_grids(tmp_path):
    """--grid dt=... and --grid M=...: which sample times work; a dt that does not divide
    t_end and an M out of range are rejected rows; a row equals `sbcontrol run --dt --M`."""
    out = tmp_path / "s"
    assert main(["sweep", EX, "--grid", "dt=0.001,0.002,0.003", "--grid", "M=1,20",
                 "--t-end", "0.01", "--workers", "2", "--out", str(out), "--no-plot"]) == 0
    rows = _rows(out)
    assert [(r["dt"], r["M"], r["status"]) for r in rows] == [
        (0.001, 1.0, "rejected"), (0.001, 20.0, "ok"), (0.002, 1.0, "rejected"),
        (0.002, 20.0, "ok"), (0.003, 1.0, "rejected"), (0.003, 20.0, "rejected")]
    assert "multiple of dt" in rows[5]["reason"] and "between 2 and" in rows[0]["reason"]
    single = tmp_path / "one"
    assert main(["run", EX, "--dt", "0.002", "--M", "20", "--t-end", "0.01", "--out",
                 str(single), "--no-plot"]) == 0
    varpi = np.abs(read_csv(single / "result.csv")["varpi"])
    assert rows[3]["final_error"] == pytest.approx(varpi[-1], rel=1e-12, abs=1e-12)
    assert rows[1]["final_error"] != rows[3]["final_error"]
    assert main(["sweep", EX, "--grid", "dt=0.001,0.002", "--dt", "0.001", "--out",
                 str(tmp_path / "x")]) == 2
    assert main(["sweep", EX, "--plant-grid", "dt=0.001,0.002", "--out",
                 str(tmp_path / "x")]) == 2


@pytest.mark.slow
def test_a_dying_dask_worker_costs_only_its_run(tmp_path):
    """Dask worker processes (a nanny restarts a dead one): the run that kills its worker
    becomes a row with status error (KilledWorker), the others are ok."""
    distributed = pytest.importorskip("distributed")
    import dask
    axes = [sweep.parse_axis("r=20,21,22", "--plant-grid", CRASH)]
    # one run in flight per worker thread (else the scheduler may have handed the dying
    # worker the next run too), no retry of the run that kills its worker
    with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                          "distributed.scheduler.worker-saturation": 1.0}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                     dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        info = sweep.run_sweep(CRASH, tmp_path, axes=axes, t_end=0.02, progress=False,
                               plot=False, engine=sweep.DaskEngine(client))
    assert [r["status"] for r in info["rows"]] == ["ok", "error", "ok"]
    assert "KilledWorker" in info["rows"][1]["reason"]
