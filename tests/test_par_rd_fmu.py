"""n_w = 0 through the FMUs: FMI 2 (pythonfmu) and FMI 3 (pythonfmu3) plant/controller
of the pure reaction-diffusion examples agree with the in-process loop and validate."""
from __future__ import annotations

import numpy as np
import pytest

from fmu_support import Instance3, build_kwargs, built, built3, example, fmu_dir


@pytest.mark.parametrize("name", ["rd-dirichlet", "thesis-rd", "csl2024-tracking"])
def test_fmi2_loop_agrees_with_in_process(name):
    """n_w = 0 examples and the PDE-ODE tracking example (κ(t, w) inside the FMU)."""
    from fmpy.validation import validate_fmu

    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.loop import run_closed_loop
    ex = example(name)
    built(name, 30)
    ref = run_closed_loop(ex, t_end=0.1, M=30)
    res = run_fmu_closed_loop(ex, t_end=0.1, M=30, fmu_dir=fmu_dir(name, 30),
                              **build_kwargs(name))
    a, b = ref.columns(), res.columns()
    assert list(a) == list(b) and ("w[1]" in a) == (name == "csl2024-tracking")
    assert max(float(np.max(np.abs(a[k] - b[k]))) for k in a) <= 1e-9
    for role, path in built(name, 30).items():
        assert validate_fmu(str(path)) == [], role


def test_no_ode_fmi3_loop_agrees_with_in_process():
    pytest.importorskip("pythonfmu3", reason="pythonfmu3 not installable here")
    from fmpy.validation import validate_fmu

    from sbcontrol_core.loop import run_closed_loop
    name = "rd-dirichlet"
    ex = example(name)
    paths = built3(name, 30)
    for kind, path in paths.items():
        assert validate_fmu(str(path)) == [], kind
    K = 40
    ref = run_closed_loop(ex, t_end=K * ex.dt, M=30)
    p, c = Instance3(paths["plant_cs"], "p3"), Instance3(paths["controller_cs"], "c3")
    try:
        us = []
        for k in range(K + 1):
            c.set("x", p.get("x"))
            u = c.get("u")
            us.append(u[0])
            if k < K:
                p.set("u", u)
                p.fmu.doStep(k * ex.dt, ex.dt)
                c.fmu.doStep(k * ex.dt, ex.dt)
        np.testing.assert_allclose(np.array(us), ref.u[:, 0], rtol=0, atol=1e-9)
    finally:
        p.close()
        c.close()


def test_fmi2_input_polynomial_through_fmu_derivatives_equals_in_process():
    """hold_order = 3 through the FMUs: the controller gives u', u'', u''' at t_k as
    fmi2GetRealOutputDerivatives, the master hands them to the plant by
    fmi2SetRealInputDerivatives, and the loop equals the in-process one (same numbers),
    which matches the exact solution where the zero-order hold diverges (dt = 10 ms)."""
    from fmus.native import find_compiler
    if find_compiler() is None:
        pytest.skip("no C compiler: the stock pythonfmu binary has no input derivatives")
    from fmpy import read_model_description

    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.loop import run_closed_loop
    name = "rd-dirichlet"
    ex = example(name)
    paths = built(name, 30)
    cs = {r: read_model_description(str(p)).coSimulation for r, p in paths.items()}
    assert cs["plant"].canInterpolateInputs and cs["controller"].maxOutputDerivativeOrder == 8
    params = {"hold_order": 3}
    ref = run_closed_loop(ex, t_end=1.0, dt=0.01, M=30, params=params)
    res = run_fmu_closed_loop(ex, t_end=1.0, dt=0.01, M=30, params=params,
                              fmu_dir=fmu_dir(name, 30))
    a, b = ref.columns(), res.columns()
    assert max(float(np.max(np.abs(a[k] - b[k]))) for k in a) <= 1e-12
    assert np.max(res.diagnostics["e_exact"]) < 1e-6
    # the zero-order hold diverges at dt = 10 ms: the loop stops at its bound (issue 21)
    from sbcontrol_core.loop import ClosedLoopDiverged
    with pytest.raises(ClosedLoopDiverged, match="closed loop unstable") as info:
        run_fmu_closed_loop(ex, t_end=1.0, dt=0.01, M=30, fmu_dir=fmu_dir(name, 30))
    zoh = info.value.result
    assert np.max(zoh.diagnostics["e_exact"]) > 1e-3          # what the derivatives remove


def test_fmi2_derivative_calls_follow_the_standard():
    """Through the raw C API: plant input derivatives of u only (orders 1..8), consumed by
    the next doStep (a step without them holds u); controller output derivatives equal
    the core's control_hold; wrong references, orders or causality are fmi2Error with a
    log, and the instance stays usable."""
    from fmus.native import find_compiler
    if find_compiler() is None:
        pytest.skip("no C compiler")
    import ctypes as C

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from sbcontrol_core.examples import resolve_parameters
    name = "rd-dirichlet"
    ex = example(name)
    paths = built(name, 30)

    def open_(role):
        md = read_model_description(str(paths[role]))
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(paths[role])),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=role)
        f.instantiate(loggingOn=True, callbacks=None)
        f.setupExperiment(startTime=0.0)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        return f, vr

    def raw(f, fname, vrs, orders, values):
        n = len(vrs)
        v = (C.c_double * n)(*values)
        return f._functions[fname](f.component, (C.c_uint * n)(*vrs), n,
                                   (C.c_int * n)(*orders), v), list(v)

    plant, pvr = open_("plant")
    ctrl, cvr = open_("controller")
    try:
        ctrl.setInteger([cvr["hold_order"]], [3])
        ctrl.setReal([cvr["hold_dt"]], [0.01])
        for f in (plant, ctrl):
            f.enterInitializationMode()
            f.exitInitializationMode()
        x = plant.getReal([pvr[f"x[{j}]"] for j in range(31)])
        ctrl.setReal([cvr[f"x[{j}]"] for j in range(31)], x)
        u = ctrl.getReal([cvr["u"]])[0]
        st, d = raw(ctrl, "fmi2GetRealOutputDerivatives", [cvr["u"]] * 4, [1, 2, 3, 4], [0] * 4)
        values = resolve_parameters(ex, {"hold_order": 3, "hold_dt": 0.01})
        core = ex.make_controller(values, 30)
        expect = core.control_hold(0.0, np.zeros(0), np.array(x).reshape(1, 31), 0.01)
        assert st == 0 and u == pytest.approx(expect[0], abs=1e-14)
        np.testing.assert_allclose(d, np.r_[expect[1:], 0.0], rtol=0, atol=1e-12)
        # errors (fmi2Error is sticky until fmi2Reset, FMI 2.0 2.1.3): a PDE output of the
        # plant, order 0 / 9, an input of the controller
        for f, fname, vr, order in ((plant, "fmi2SetRealInputDerivatives", pvr["x[3]"], 1),
                                    (plant, "fmi2SetRealInputDerivatives", pvr["u"], 0),
                                    (plant, "fmi2SetRealInputDerivatives", pvr["u"], 9),
                                    (ctrl, "fmi2GetRealOutputDerivatives", cvr["x[2]"], 1)):
            assert raw(f, fname, [vr], [order], [1.0])[0] == 3, (fname, vr, order)
            f.reset()
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            f.exitInitializationMode()
        # consumed by the step: two steps with derivatives set only before the first equal
        # a core plant stepped with them, then without
        core_plant = ex.make_plant(resolve_parameters(ex))
        u0 = plant.getReal([pvr["x[30]"]])[0]
        plant.setReal([pvr["u"]], [u0])
        assert raw(plant, "fmi2SetRealInputDerivatives", [pvr["u"]] * 2, [1, 2], [0.5, -2.0])[0] == 0
        plant.doStep(0.0, 0.01)
        plant.doStep(0.01, 0.01)
        core_plant.step([u0], 0.01, [0.5, -2.0])
        core_plant.step([u0], 0.01)
        got = plant.getReal([pvr[f"x[{j}]"] for j in range(31)])
        np.testing.assert_allclose(got, core_plant.outputs(30).x[0], rtol=0, atol=1e-14)
    finally:
        for f in (plant, ctrl):
            try:
                f.terminate()
                f.freeInstance()
            except Exception:
                pass


def test_input_polynomial_needs_fmus_that_declare_derivatives(tmp_path, monkeypatch):
    """FMUs with pythonfmu's stock binary declare neither capability; the FMU loop then
    refuses hold_order > 0 with a reason instead of silently holding u."""
    from fmpy import read_model_description

    from fmus.build import build_example
    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.base import SbcontrolError
    monkeypatch.setenv("SBCONTROL_STOCK_BINARY", "1")
    paths = build_example("rd-dirichlet", 20, tmp_path)
    assert not read_model_description(str(paths["plant"])).coSimulation.canInterpolateInputs
    assert not read_model_description(str(paths["controller"])).coSimulation.maxOutputDerivativeOrder
    with pytest.raises(SbcontrolError, match="maxOutputDerivativeOrder >= 3"):
        run_fmu_closed_loop(example("rd-dirichlet"), t_end=0.02, dt=0.01, M=20,
                            params={"hold_order": 3}, fmu_dir=tmp_path)
    with pytest.raises(SbcontrolError, match="hold_dt"):
        run_fmu_closed_loop(example("rd-dirichlet"), t_end=0.02, dt=0.01, M=20,
                            params={"hold_order": 3, "hold_dt": 0.02}, fmu_dir=tmp_path)
