"""FMI 3.0 variants (pythonfmu3): model-exchange plant, CS plant and controller with arrays."""
from __future__ import annotations

import numpy as np
import pytest

from fmu_support import REAL, Instance3, built3, example, has_example

pytest.importorskip("pythonfmu3", reason="pythonfmu3 not installable here (extra 'hosts')")
CASES = [("fmu-dummy", 10)] + ([(REAL, 30)] if has_example(REAL) else []) + \
    ([("automatica2023", 20)] if has_example("automatica2023") else [])   # hyperbolic pair


def _every_example():
    """FMI 3: every registered example with the plant/controller pair (the regulation
    example's three FMUs have their own FMI 3 test in test_fmu_regulation.py)."""
    from sbcontrol_core.examples import example_names, get_example
    out = []
    for n in example_names():
        if n not in dict(CASES) and not get_example(n).fmu_roles:
            out.append((n, 20 if n.startswith("automatica") else 30))
    return CASES + out


ALL = _every_example()


@pytest.mark.parametrize("name,M", ALL, ids=[c[0] for c in ALL])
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
    from fmpy.fmi1 import FMICallException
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
    try:                                  # fmi3Error (native binary) or logged only (stock)
        fmu.exitInitializationMode()
        fmu.terminate()
    except FMICallException:
        pass
    assert any(b"continuous states" in (m[-1] if isinstance(m[-1], bytes) else
                                        str(m[-1]).encode()) for m in msgs), msgs
    fmu.freeInstance()


@pytest.mark.parametrize("name,M", ALL, ids=[c[0] for c in ALL])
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
            has_w = "w" in p.var                 # n_w = 0: no (empty) w variable
            w, x = (p.get("w") if has_w else np.zeros(0)), p.get("x")
            if has_w:
                c.set("w", w)
            c.set("x", x)
            u = c.get("u")
            us.append(u)
            ws.append(w)
            if k < K:
                p.set("u", u)
                p.fmu.doStep(k * ex.dt, ex.dt)
                c.fmu.doStep(k * ex.dt, ex.dt)
        np.testing.assert_allclose(np.array(us).reshape(ref.u.shape), ref.u, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.array(ws).reshape(ref.w.shape), ref.w, rtol=0, atol=1e-9)
        # whole-state snapshot of the FMI 3 plant: restore reproduces bit for bit
        st = p.fmu.getFMUState()
        u_test = [0.2] * ref.u.shape[1]
        p.set("u", u_test)
        p.fmu.doStep(K * ex.dt, ex.dt)
        first = p.get("x")
        p.fmu.setFMUState(st)
        p.set("u", u_test)
        p.fmu.doStep(K * ex.dt, ex.dt)
        np.testing.assert_array_equal(p.get("x"), first)
    finally:
        p.close()
        c.close()


def test_fmi3_state_bytes_are_data_only_and_checked():
    """Serialized FMI 3 state: a foreign or corrupted byte string is rejected with a
    logged error and the instance keeps its state; a genuine one restores exactly."""
    from fmpy.fmi1 import FMICallException
    paths = built3("fmu-dummy", 10)
    p = Instance3(paths["plant_cs"], "p3s")
    try:
        p.set("u", [0.3])
        p.fmu.doStep(0.0, 0.01)
        st = p.fmu.getFMUState()
        data = p.fmu.serializeFMUState(st)
        assert b"pickle" not in data and bytes(data)[:1] != b"\x80"     # no pickle stream
        x_saved = p.get("x")
        p.fmu.doStep(0.01, 0.01)
        for bad in (bytes(data)[:-7], b"\x80\x04garbage", bytes(data).replace(b"format", b"formet")):
            try:
                st_bad = p.fmu.deserializeFMUState(bad)
                p.fmu.setFMUState(st_bad)
            except FMICallException:
                pass
        x_now = p.get("x")
        p.fmu.setFMUState(p.fmu.deserializeFMUState(data))
        np.testing.assert_array_equal(p.get("x"), x_saved)
        assert not np.array_equal(x_now, x_saved)
    finally:
        p.close()


@pytest.mark.slow       # the FMI 2 twin (test_fmu_adapters) runs by default
@pytest.mark.skipif(not has_example("automatica2023"), reason="hyperbolic example missing")
def test_fmi3_hyperbolic_controller_loads_its_bundled_kernel(tmp_path):
    """The FMI 3 build bundles the kernel like the FMI 2 one: a fresh process with an
    empty kernel cache instantiates the controller and writes nothing to the cache."""
    import os
    import subprocess
    import sys
    import zipfile

    from fmu_support import tmpdir
    paths = built3("automatica2023", 20)
    names = zipfile.ZipFile(paths["controller_cs"]).namelist()
    assert any(n.startswith("resources/sbcontrol_core/examples/data/automatica2023_kernel_N")
               for n in names), names
    cache = tmp_path / "empty_cache"
    cache.mkdir()
    script = f"""
import os
from fmpy import simulate_fmu
r = simulate_fmu({str(paths['controller_cs'])!r}, stop_time=0.004, output_interval=0.002)
print('OK', len(r), flush=True)
os._exit(0)
"""
    env = {**os.environ, "SBCONTROL_CACHE": str(cache)}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=str(tmpdir()), timeout=300, env=env)
    assert out.returncode == 0 and "OK" in out.stdout, out.stdout[-2000:] + out.stderr[-2000:]
    assert list(cache.iterdir()) == [], "the FMU solved a kernel instead of loading the bundled one"


def test_model_exchange_update_discrete_states_writes_its_flags():
    """A master that starts the output flags of fmi3UpdateDiscreteStates at true (as the
    Modelica Reference-FMUs' fmusim does) gets them written false: no event iteration
    for ever (pythonfmu3 0.3.4 alone never writes two of them)."""
    import shutil
    import tempfile
    from ctypes import byref

    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Model, fmi3Boolean, fmi3Float64
    path = built3("fmu-dummy", 10)["plant_me"]
    md = read_model_description(str(path))
    unzip = extract(str(path), unzipdir=tempfile.mkdtemp())
    fmu = FMU3Model(guid=md.guid, unzipDirectory=unzip,
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
    try:
        fmu.instantiate()
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        flags = [fmi3Boolean(True) for _ in range(5)]
        t_next = fmi3Float64(1.0)
        fmu.fmi3UpdateDiscreteStates(fmu.component, *(byref(f) for f in flags), byref(t_next))
        assert [bool(f.value) for f in flags] == [False] * 5
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def test_fmi3_cs_fmus_declare_and_take_variable_steps():
    """pythonfmu3 writes canHandleVariableCommunicationStepSize="false"; the binding takes
    any step > 0, so the FMUs say true, and steps of varying length give the core plant's
    numbers."""
    from fmpy import read_model_description

    from sbcontrol_core.examples import resolve_parameters
    ex = example("csl2024")
    paths = built3("csl2024", 30)
    for kind in ("plant_cs", "controller_cs"):
        md = read_model_description(str(paths[kind]))
        assert md.coSimulation.canHandleVariableCommunicationStepSize, kind
    core = ex.make_plant(resolve_parameters(ex))
    p = Instance3(paths["plant_cs"], "p3")
    try:
        t = 0.0
        for h in (3.7e-4, 1.63e-3, 1e-3, 2.9e-3):
            p.set("u", [0.3])
            p.fmu.doStep(t, h)
            core.step([0.3], h)
            t += h
        np.testing.assert_allclose(p.get("x"), core.outputs(30).x.ravel(), rtol=0, atol=1e-12)
    finally:
        p.close()
