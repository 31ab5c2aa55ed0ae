"""Closed loop through the FMUs (fmpy) vs in-process, CLI --fmu, SSP with fmpy.ssp."""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from fmu_support import REAL, built, build_kwargs, example, fmu_dir, has_example, tmpdir

pytestmark = pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet")


def _max_diff(a, b):
    ca, cb = a.columns(), b.columns()
    assert list(ca) == list(cb)
    diffs = {k: float(np.max(np.abs(ca[k] - cb[k]))) for k in ca}
    diffs["x"] = float(np.max(np.abs(a.x - b.x)))
    return diffs


def _in_process(ex, **kw):
    from sbcontrol_core.loop import run_closed_loop
    return run_closed_loop(ex, **kw)


def _fmu_run(name, M, **kw):
    from sbcontrol.cosim import run_fmu_closed_loop
    built(name, M)
    return run_fmu_closed_loop(example(name), M=M, fmu_dir=fmu_dir(name, M),
                               **build_kwargs(name), **kw)


def test_fmu_loop_agrees_with_in_process_loop():
    """Default csl2024 settings (t_end = 5 s, dt = 1 ms, M = 30): every column
    of result.csv (and the PDE samples) within 1e-9."""
    ex = example(REAL)
    ref = _in_process(ex, M=30)
    res = _fmu_run(REAL, 30)
    assert res.settings["mode"] == "fmu"
    assert res.time.shape == ref.time.shape
    diffs = _max_diff(ref, res)
    assert max(diffs.values()) <= 1e-9, diffs


def test_fmpy_marshalling_and_fast_path_agree():
    a = _fmu_run(REAL, 30, t_end=0.05, fast=True)
    b = _fmu_run(REAL, 30, t_end=0.05, fast=False)
    assert max(_max_diff(a, b).values()) <= 1e-9


def _every_example():
    """Every registered example with the plant/controller pair (the three-FMU regulation
    loop has its own tests in test_fmu_regulation.py), and the test dummy."""
    from sbcontrol_core.examples import example_names, get_example
    names = [n for n in example_names() if n != REAL and not get_example(n).fmu_roles]
    # rope-transport's FMU loop = in-process has its own test (test_ropes_fmu.py)
    return ["fmu-dummy"] + [pytest.param(n, marks=pytest.mark.slow) if n == "rope-transport" else n
                            for n in names]


@pytest.mark.parametrize("name", _every_example())
def test_other_examples_agree(name):
    """FMI 2: every example's FMUs validate and close the loop as in-process (<= 1e-9)."""
    if name != "fmu-dummy" and not has_example(name):
        pytest.skip(f"{name} not written yet")
    ex = example(name)
    M = 10 if name == "fmu-dummy" else 30
    t_end = min(ex.t_end, 100 * ex.dt)
    ref = _in_process(ex, t_end=t_end, M=M)
    res = _fmu_run(name, M, t_end=t_end)
    diffs = _max_diff(ref, res)
    assert max(diffs.values()) <= 1e-9, diffs
    from fmpy.validation import validate_fmu
    for role, path in built(name, M).items():
        assert validate_fmu(str(path)) == [], (name, role)


def test_cli_run_fmu_writes_the_result_files(monkeypatch, capsys):
    from sbcontrol.cli import main
    from sbcontrol.results import read_csv
    built(REAL, 30)
    monkeypatch.setenv("SBCONTROL_FMU_DIR", str(fmu_dir(REAL, 30).parent / "cli"))
    # the CLI builds into SBCONTROL_FMU_DIR/M30 when the FMUs are missing there
    out = tmpdir()
    assert main(["run", REAL, "--fmu", "--t-end", "0.1", "--out", str(out)]) == 0
    for f in ("result.csv", "summary.json", "closed_loop.png"):
        assert (out / f).stat().st_size > 0
    info = json.loads((out / "summary.json").read_text())
    assert info["settings"]["mode"] == "fmu"
    cols = read_csv(out / "result.csv")
    assert cols["time"][-1] == pytest.approx(0.1)
    assert "varpi" in cols and np.all(np.isfinite(cols["u"]))
    assert REAL in capsys.readouterr().out


def test_ssp_file_runs_with_fmpy_ssp():
    from fmpy.ssp.simulation import simulate_ssp

    from sbcontrol.cosim import ssp_parameter_set, write_ssp
    from sbcontrol_core.examples import resolve_parameters
    from sbcontrol_core.loop import run_closed_loop
    ex = example(REAL)
    built(REAL, 30)
    path = write_ssp(ex, tmpdir() / "closed_loop.ssp", M=30, fmu_dir=fmu_dir(REAL, 30))
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        ssd = z.read("SystemStructure.ssd").decode()
    assert {"SystemStructure.ssd", "resources/plant.fmu", "resources/controller.fmu",
            "resources/plant.ssv", "resources/controller.ssv"} <= names
    assert "ParameterBinding" in ssd and 'startConnector="x[30]"' in ssd
    # fmpy.ssp ignores ParameterBindings: pass the parameters explicitly
    values = resolve_parameters(ex)
    t_end = 0.5
    res = simulate_ssp(str(path), stop_time=t_end, step_size=ex.dt,
                       parameter_set=ssp_parameter_set(ex, values))
    ref = run_closed_loop(ex, t_end=t_end)
    assert len(res) == len(ref.time) - 1
    # fmpy.ssp is a Jacobi master: every connector starts at 0; in step k each FMU gets
    # the connector values, steps from t_k and publishes its outputs, then the
    # connections are applied; row k holds the values after step k.  The same master on
    # the core objects (the controller sees the plant one step late, zeros at first):
    plant, ctrl = ex.make_plant(values), ex.make_controller(values, 30)
    w_c, x_c, u_c = np.zeros(2), np.zeros((1, 31)), np.zeros(1)
    w_rows, u_rows = [], []
    for k in range(len(res)):
        plant.step(u_c, ex.dt)
        u_new = np.asarray(ctrl.control(k * ex.dt, w_c, x_c), dtype=float)
        out = plant.outputs(30)
        w_c, x_c, u_c = out.w, out.x, u_new
        w_rows.append(out.w.copy())
        u_rows.append(u_new[0])
    w_rows = np.array(w_rows)
    np.testing.assert_allclose(res["plant.w[1]"], w_rows[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res["plant.w[2]"], w_rows[:, 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res["controller.u"], u_rows, rtol=0, atol=1e-9)
    # and the lag costs only O(dt) against the Gauss-Seidel loop
    np.testing.assert_allclose(res["plant.w[1]"], ref.w[1:, 0], atol=5e-3)
