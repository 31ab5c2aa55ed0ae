"""What `sbcontrol run` writes and reports: stale files, diverging and stopped loops, and
figure limits/labels from the data (issue 10, items 4, 5, 9-11)."""
import dataclasses
import json

import numpy as np
import pytest

from sbcontrol.cli import main
from sbcontrol.results import (GROWTH_LIMIT, assess, log_limits, plot_closed_loop, read_csv,
                               summary)
from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import get_example
from sbcontrol_core.loop import ClosedLoopAborted, ClosedLoopResult, run_closed_loop


def test_no_plot_rerun_removes_the_old_figure(tmp_path):
    out = tmp_path / "o"
    argv = ["run", "csl2024", "--t-end", "0.02", "--dt", "0.002", "--out", str(out)]
    assert main(argv) == 0 and (out / "closed_loop.png").exists()
    assert main(argv[:-2] + ["--t-end", "0.01", "--out", str(out), "--no-plot"]) == 0
    assert not (out / "closed_loop.png").exists()
    assert read_csv(out / "result.csv")["time"][-1] == pytest.approx(0.01)


def _result(w, x_inf, u=None):
    n = len(x_inf)
    u = np.zeros((n, 1)) if u is None else np.asarray(u, dtype=float).reshape(n, 1)
    return ClosedLoopResult(example="synthetic", time=np.arange(n) * 0.1, u=u,
                            w=np.asarray(w, dtype=float).reshape(n, -1),
                            x_inf=np.asarray(x_inf, dtype=float), diagnostics={},
                            x=np.zeros((n, 1, 3)))


def test_assess_growth_and_non_finite_values():
    t = np.arange(11) * 0.1
    decaying = _result(np.exp(-t), 0.5 * np.exp(-t))
    assert assess(decaying) == ("ok", "")
    growing = _result(np.exp(3 * t), 0.5 * np.exp(-t))        # |w| 1 -> e^3 = 20.1
    status, msg = assess(growing)
    assert status == "diverged" and "grew from 1 at t = 0 to 20.1 at t = 1 s" in msg
    limit = _result(np.full(11, 1.0), np.r_[np.zeros(10), GROWTH_LIMIT])   # exactly 10x: ok
    assert assess(limit)[0] == "ok"
    assert assess(_result(np.zeros(11), np.r_[np.zeros(10), 1e-15]))[0] == "ok"  # noise on 0
    assert assess(_result(np.zeros(11), np.r_[np.zeros(10), 1e-3]))[0] == "diverged"
    nan = _result(np.exp(-t), np.r_[0.5 * np.exp(-t[:7]), np.nan, np.inf, np.nan, np.nan])
    status, msg = assess(nan)
    assert status == "diverged" and msg == "non-finite values in x_inf from t = 0.7 s on"
    # an unstable loop cut off mid-oscillation: ends below 10x, peaks above 100x
    osc = np.r_[1.0, 5.0, 300.0, 40.0, -200.0, 9.0]
    status, msg = assess(_result(osc, np.zeros(6)))
    assert status == "diverged" and "to 300 at t = 0.2 s (more than 100x)" in msg
    assert assess(_result(np.r_[1.0, 99.0, 5.0], np.zeros(3)))[0] == "ok"   # a large transient
    # with a reference w_r the error w - w_r counts, not w
    ref = np.column_stack([np.exp(3 * t)])
    assert assess(_result(np.exp(3 * t) + 0.1 * np.exp(-t), 0.01 * np.ones(11)), ref)[0] == "ok"


def test_diverging_loop_exits_3_and_keeps_its_results(tmp_path, capsys):
    """The issue's case: point samples at M = 30 alias and the loop diverges.  The loop
    stops at the first sample beyond 100x its initial size (issue 21: it used to run on to
    t_end, x_inf = 1.8e3) and says which signal left the bound and when."""
    out = tmp_path / "o"
    assert main(["run", "automatica2023", "--M", "30", "--set", "sensor_average=0",
                 "--out", str(out), "--no-plot"]) == 3
    err = capsys.readouterr().err
    cols = read_csv(out / "result.csv")
    t_stop = cols["time"][-1]
    assert f"closed loop unstable: x_inf = {cols['x_inf'][-1]:.3g} at t = {t_stop:g} s" in err
    assert cols["time"].size < 1501
    size = np.maximum(np.sqrt(sum(cols[f"w[{i}]"] ** 2 for i in (1, 2, 3))), cols["x_inf"])
    assert size[-1] > 100 * size[0] and np.all(size[:-1] <= 100 * size[0])   # the first one
    info = json.loads((out / "summary.json").read_text())
    assert info["status"] == "diverged" and info["final_x_inf"] == cols["x_inf"][-1]


def _nan_controller_example(k_nan):
    """csl2024 whose controller returns NaN from sample k_nan on (the plant then raises)."""
    ex = get_example("csl2024")

    def make_controller(params, M):
        inner = ex.make_controller(params, M)

        class NanAfter:
            k = 0

            def control(self, t, w, x):
                u = inner.control(t, w, x)
                NanAfter.k += 1
                return u if NanAfter.k <= k_nan else np.full_like(np.atleast_1d(u), np.nan)
        return NanAfter()
    return dataclasses.replace(ex, make_controller=make_controller)


def test_plant_rejecting_nan_mid_run_loses_no_rows():
    ref = run_closed_loop(get_example("csl2024"), t_end=0.02, dt=1e-3)
    with pytest.raises(ClosedLoopAborted) as info:
        run_closed_loop(_nan_controller_example(10), t_end=0.02, dt=1e-3)
    exc = info.value
    assert isinstance(exc.cause, SbcontrolError) and "non-finite" in str(exc.cause)
    assert "stopped after 11 recorded samples (t = 0..0.01 s): u contains non-finite" in str(exc)
    res = exc.result
    assert res.time.size == 11 and res.settings["mode"] == "in-process"
    assert np.isnan(res.u[10, 0])                         # row k = 10 holds the bad input
    for name, col in res.columns().items():               # rows 0..9 identical to a good run
        assert np.array_equal(col[:10], ref.columns()[name][:10]), name
    assert np.array_equal(res.x[:10], ref.x[:10])
    assert summary(res, str(exc))["status"] == "stopped"


def test_unstable_loop_stops_at_its_bound_and_writes_the_rows(tmp_path, capsys):
    """k0 = -6 makes the ODE unstable.  It used to run on until the controller's series
    blew up at t = 2.11 s and was reported as "series diverged: increase n_series" (issue
    21: the cause is the gain); now the loop stops at the first sample where its state
    exceeds 100x the initial one and names the signal and the time."""
    out = tmp_path / "o"
    assert main(["run", "csl2024", "--set", "k0=-6", "--out", str(out)]) == 3
    err = capsys.readouterr().err
    cols = read_csv(out / "result.csv")
    t_stop = cols["time"][-1]
    assert f"closed loop unstable: x_inf = {cols['x_inf'][-1]:.3g} at t = {t_stop:g} s" in err
    assert "n_series" not in err and 1.0 < t_stop < 2.11
    assert "Warning" not in err and len(err.strip().splitlines()) == 1     # no raw numpy
    size0 = max(np.hypot(cols["w[1]"][0], cols["w[2]"][0]), cols["x_inf"][0])
    assert cols["x_inf"][-1] > 100 * size0 and np.all(cols["x_inf"][:-1] <= 100 * size0)
    good = run_closed_loop(get_example("csl2024"), t_end=1.0, params={"k0": -6.0}).columns()
    for name in good:                     # the CSV keeps full precision: equal bit for bit
        assert np.array_equal(cols[name][:1001], good[name]), name
    info = json.loads((out / "summary.json").read_text())
    assert info["status"] == "diverged" and "x_inf" in info["status_message"]
    assert (out / "closed_loop.png").exists()


def test_log_limits_from_the_data():
    """The limits contain every value (issue 21: the 1st-percentile rule and a 12-decade cap
    cut data off, e.g. rd-dirichlet's |e_exact| below 1e-14); values under the machine
    precision floor eps * max are drawn on the floor line, which bounds the axis."""
    from sbcontrol.results import FLOOR_EPS, log_floor
    col1 = np.r_[0.0, np.logspace(-6, 0, 200)]        # an exact zero (inv[2](0)) and 1e-6..1
    lo, hi = log_limits([col1, np.full(10, 1e-3)])
    assert (lo, hi) == (1e-6, 10.0) and log_floor([col1]) is None
    lo, hi = log_limits([np.r_[np.full(50, 1e-30), np.ones(200)]])
    assert (lo, hi) == (1e-16, 10.0) and lo <= FLOOR_EPS    # down to the floor, not below
    assert log_floor([np.r_[1e-30, np.ones(200)]]) == FLOOR_EPS
    lo, hi = log_limits([np.r_[3e-14, np.ones(20)]])   # a small value is kept in view
    assert lo == 1e-14 and log_floor([np.r_[3e-14, np.ones(20)]]) is None
    assert log_limits([np.zeros(5)]) == (1e-3, 1.0)


def test_csl2024_figure_is_honest(tmp_path):
    res = run_closed_loop(get_example("csl2024"), t_end=0.5, dt=1e-3,
                          params={"k0": 4.0, "w0": (1.5, -1.0)})
    info = plot_closed_loop(res, tmp_path / "f.png")
    x = info["x"]
    u = res.u[:, 0]
    # u(0) = -6.0 is the minimum of x (the row z = 1 is u): outside the colour range,
    # marked by an arrow, and stated; the u panel shows it unclipped
    assert x["min"] == pytest.approx(u.min()) and x["min"] < -x["vmax"]
    assert x["extend"] in ("min", "both")
    lo, hi = info["u_ylim"]
    assert lo <= u.min() and hi >= u.max()
    assert "dt = 1 ms" in info["title"] and "M = 30" in info["title"]
    assert "k0=4" in info["title"] and "w0=1.5,-1" in info["title"]
    assert "varpi" in info["diagnostics_ylabel"]
    pos = np.abs(res.diagnostics["varpi"])
    lo, hi = info["diagnostics_ylim"]
    assert lo <= pos[pos > 0].min() < 10 * lo and 1.2 * pos.max() <= hi < 12 * pos.max()


def test_automatica2023_figure_names_and_limits(tmp_path):
    res = run_closed_loop(get_example("automatica2023"), t_end=0.5, M=30)
    inv = np.abs(np.column_stack(list(res.diagnostics.values())))
    assert inv[0, 1] == 0.0                            # the exact zero that was floored to 1e-16
    info = plot_closed_loop(res, tmp_path / "f.png")
    assert [k for k in info if k.startswith("x_")] == ["x_{-,1}", "x_{-,2}", "x_{+,1}",
                                                       "x_{+,2}"]
    lo, hi = info["diagnostics_ylim"]
    pos = inv[inv > 0]
    floor = info["diagnostics_floor"] or 0.0
    assert lo <= max(pos.min(), floor) < 10 * lo and 1.2 * pos.max() <= hi < 12 * pos.max()
    assert info["diagnostics"] == ["inv[1]", "inv[2]"] and "invariant" in info["diagnostics_ylabel"]
    assert info["reference"] is False and "M = 30" in info["title"]


def test_tracking_reports_the_tracking_error(tmp_path, capsys):
    from sbcontrol_core.examples.automatica2023 import flat_reference
    out = tmp_path / "o"
    assert main(["run", "automatica2023", "--set", "tracking=1", "--M", "30",
                 "--out", str(out), "--no-plot"]) == 0
    line = capsys.readouterr().out
    cols = read_csv(out / "result.csv")
    w = np.column_stack([cols[f"w[{i}]"] for i in (1, 2, 3)])
    wr = np.array([flat_reference(t)[0] for t in cols["time"]])
    err = np.linalg.norm(w - wr, axis=1)
    info = json.loads((out / "summary.json").read_text())
    assert info["final_tracking_error"] == pytest.approx(err[-1], rel=1e-12)
    assert info["final_tracking_error"] < 2e-3 * info["final_w_norm"]   # |w| stays ~0.15
    assert f"|w(T) - w_r(T)| = {err[-1]:.3e}" in line and "|w(T)| =" not in line
    assert "tracking=1" in line


def test_the_headline_error_is_what_the_example_declares(tmp_path, capsys):
    """Example.error_columns: the diagnostic marked headline, else the first declared error
    with its siblings; summary.json, the CLI line and the sweeps report it (no name lists)."""
    from sbcontrol.sweep import error_diagnostic
    from sbcontrol_core.examples import Diagnostic
    base = get_example("csl2024")
    ex = dataclasses.replace(base, diagnostic_names=("a[1]", "a[2]", "b", "s"), diagnostic_info=(
        Diagnostic("s", "s", kind="signal"), Diagnostic("a[1]", "a_1"),
        Diagnostic("a[2]", "a_2"), Diagnostic("b", "b")))
    assert ex.error_columns == ("a[1]", "a[2]") and error_diagnostic(ex) == ("a", ("a[1]", "a[2]"))
    marked = dataclasses.replace(ex, diagnostic_info=ex.diagnostic_info[:3]
                                 + (Diagnostic("b", "b", headline=True),))
    assert marked.error_columns == ("b",) and error_diagnostic(marked) == ("b", ("b",))
    assert dataclasses.replace(ex, diagnostic_info=ex.diagnostic_info[:1]).error_columns == ()
    # csl2024-tracking marks its tracking error e_w, not the invariant varpi declared first
    assert get_example("csl2024-tracking").error_columns == ("e_w",)
    out = tmp_path / "o"
    assert main(["run", "csl2024-tracking", "--t-end", "0.05", "--out", str(out),
                 "--no-plot"]) == 0
    info = json.loads((out / "summary.json").read_text())
    e_w = read_csv(out / "result.csv")["e_w"]
    assert info["error_diagnostic"] == "e_w" and info["final_error"] == abs(e_w[-1])
    assert f"|e_w(T)| = {abs(e_w[-1]):.3e}" in capsys.readouterr().out


def test_figure_without_ode_and_with_recorded_reference(tmp_path):
    """n_w = 0 with the flat output y, y_ref and the error e_y as diagnostics; and w_ref[i]
    columns, which are the reference (dashed), not errors on the log axis."""
    n = 21
    t = np.arange(n) * 0.05
    y_ref = np.sin(t)
    res = ClosedLoopResult(example="synthetic", time=t, u=np.cos(t)[:, None], w=np.zeros((n, 0)),
                           x_inf=np.abs(np.sin(t)),
                           diagnostics={"y": y_ref + 1e-3 * np.exp(-t), "y_ref": y_ref,
                                        "e_y": 1e-3 * np.exp(-t)},
                           x=np.zeros((n, 1, 5)))
    info = plot_closed_loop(res, tmp_path / "a.png")
    assert info["diagnostics_ylim"] == (1e-4, 1e-2)      # e_y only: 1e-3 e^{-t}, t <= 1
    assert summary(res)["final_w_norm"] == 0.0
    w = np.column_stack([np.exp(-t), -np.exp(-t)])
    res2 = dataclasses.replace(res, w=w + 0.01, diagnostics={
        "w_ref[1]": w[:, 0], "w_ref[2]": w[:, 1], "e_w": np.full(n, np.sqrt(2) * 0.01)})
    info = plot_closed_loop(res2, tmp_path / "b.png")
    assert info["reference"] is True and info["diagnostics_ylim"] == (0.01, 0.1)
    assert summary(res2)["final_tracking_error"] == pytest.approx(np.sqrt(2) * 0.01)


def test_a_failed_rerun_leaves_the_older_results(tmp_path, monkeypatch, capsys):
    """The controller rejects the very first sample: nothing to write, and the older run's
    files stay as they were (issue 21: results are replaced only when a run ends with rows
    to write; they used to be deleted before the run), which the message says."""
    import sbcontrol.cli as cli
    ex = get_example("csl2024")

    def make_controller(params, M):
        class Rejecting:
            def control(self, t, w, x):
                raise SbcontrolError("controller rejects its input")
        return Rejecting()
    monkeypatch.setattr(cli, "get_example",
                        lambda name: dataclasses.replace(ex, make_controller=make_controller))
    out = tmp_path / "o"
    out.mkdir()
    for name in cli.OUTPUTS:
        (out / name).write_text("an older run")
    (out / "notes.txt").write_text("the user's")
    assert main(["run", "csl2024", "--t-end", "0.01", "--out", str(out)]) == 3
    assert "closed loop stopped before the first sample: controller rejects its input; " \
           f"nothing written ({out} unchanged)" in capsys.readouterr().err
    files = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert files == sorted(list(cli.OUTPUTS) + ["notes.txt"])
    assert all((out / name).read_text() == "an older run" for name in cli.OUTPUTS)
