"""FMI 3.0 variants (pythonfmu3): model-exchange plant, CS plant and controller with arrays."""
from __future__ import annotations

import numpy as np
import pytest

from fmu_support import fmu_exit_guard  # noqa: F401 (session fixture)
from fmu_support import REAL, Instance3, built3, example, has_example

pytest.importorskip("pythonfmu3", reason="pythonfmu3 not installable here (extra 'hosts')")
CASES = [("fmu-dummy", 10)] + ([(REAL, 30)] if has_example(REAL) else [])


@pytest.mark.parametrize("name,M", CASES, ids=[c[0] for c in CASES])
def test_fmi3_fmus_validate(name, M):
    from fmpy.validation import validate_fmu
    for kind, path in built3(name, M).items():
        assert validate_fmu(str(path)) == [], kind


@pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet")
def test_model_exchange_plant_with_fmpy_integrator_matches_core():
    """fmpy's CVode integrates the semi-discretized PDE-ODE (continuous states of
    the ME FMU); the core plant steps the same system with u held."""
    from fmpy import simulate_fmu

    from sbcontrol_core.examples import resolve_parameters
    ex = example(REAL)
    path = built3(REAL, 30)["plant_me"]
    t_end, u = 0.1, 0.5
    res = simulate_fmu(str(path), stop_time=t_end, start_values={"u": u},
                       relative_tolerance=1e-9, output_interval=0.01,
                       output=["w", "x", "x_inf"])
    plant = ex.make_plant(resolve_parameters(ex))
    n = int(round(t_end / ex.dt))
    for _ in range(n):
        plant.step([u], ex.dt)
    out = plant.outputs(30)
    assert res["time"][-1] == pytest.approx(t_end)
    np.testing.assert_allclose(res["w"][-1], out["w"], atol=1e-6)
    np.testing.assert_allclose(res["x"][-1], out["x"][0], atol=1e-6)
    assert res["x_inf"][-1] == pytest.approx(out["x_inf"], abs=1e-6)


@pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet")
def test_model_exchange_rejects_structural_parameter_change():
    from fmpy import read_model_description, extract
    from fmpy.fmi3 import FMU3Model
    path = built3(REAL, 30)["plant_me"]
    md = read_model_description(str(path))
    msgs = []
    fmu = FMU3Model(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
    fmu.instantiate(loggingOn=True, logMessage=lambda *a: msgs.append(a))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.enterInitializationMode()
    fmu.setInt32([vr["N_plant"]], [12])
    fmu.exitInitializationMode()          # logged, no crash
    assert any(b"continuous states" in (m[-1] if isinstance(m[-1], bytes) else
                                        str(m[-1]).encode()) for m in msgs), msgs
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("name,M", CASES, ids=[c[0] for c in CASES])
def test_fmi3_cs_closed_loop_agrees_with_in_process(name, M):
    from sbcontrol_core.loop import run_closed_loop
    ex = example(name)
    paths = built3(name, M)
    K = 40
    ref = run_closed_loop(ex, t_end=K * ex.dt, M=M)
    p, c = Instance3(paths["plant_cs"], "p3"), Instance3(paths["controller_cs"], "c3")
    try:
        us, ws = [], []
        for k in range(K + 1):
            w, x = p.get("w"), p.get("x")
            c.set("w", w)
            c.set("x", x)
            u = c.get("u")
            us.append(u[0])
            ws.append(w)
            if k < K:
                p.set("u", u)
                p.fmu.doStep(k * ex.dt, ex.dt)
                c.fmu.doStep(k * ex.dt, ex.dt)
        np.testing.assert_allclose(np.array(us), ref.u[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.array(ws), ref.w, rtol=0, atol=1e-9)
        # whole-state snapshot of the FMI 3 plant: restore reproduces bit for bit
        st = p.fmu.getFMUState()
        p.set("u", [0.2])
        p.fmu.doStep(K * ex.dt, ex.dt)
        first = p.get("x")
        p.fmu.setFMUState(st)
        p.set("u", [0.2])
        p.fmu.doStep(K * ex.dt, ex.dt)
        np.testing.assert_array_equal(p.get("x"), first)
    finally:
        p.close()
        c.close()
