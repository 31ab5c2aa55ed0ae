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
from fmpy import simulate_fmu
r = simulate_fmu({str(paths['controller_cs'])!r}, stop_time=0.004, output_interval=0.002)
print('OK', len(r), flush=True)
"""
    env = {**os.environ, "SBCONTROL_CACHE": str(cache)}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=str(tmpdir()), timeout=300, env=env)
    from fmus.native import is_native
    assert "OK" in out.stdout, out.stdout[-2000:] + out.stderr[-2000:]
    # the process ends by itself: with the native binary with status 0 (pythonfmu3's
    # stock binary, kept without a C compiler, may abort at exit: not under test here)
    assert out.returncode == 0 or not is_native(paths["controller_cs"]), out.stderr[-2000:]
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


# ------------------------------------------------ input polynomial (issue 17 item 8)
def _derivative_loop(paths, K, dt, order):
    """Gauss-Seidel FMI 3 loop: the controller's u and, for order p > 0, u'..u^(p) at t_k
    (fmi3GetOutputDerivatives) handed to the plant's der(u), der(u,2), ... inputs."""
    p = Instance3(paths["plant_cs"], "p3")
    c = Instance3(paths["controller_cs"], "c3", params={"hold_order": 3, "hold_dt": dt})
    vu = c.var["u"].valueReference
    try:
        us, consumed = [], []
        for k in range(K + 1):
            c.set("x", p.get("x"))
            u = c.get("u")
            us.append(u[0])
            if k == K:
                break
            p.set("u", u)
            if order:
                d = c.fmu.getOutputDerivatives([vu] * order, list(range(1, order + 1)))
                for m, dm in enumerate(d, 1):
                    p.set("der(u)" if m == 1 else f"der(u,{m})", [dm])
            p.fmu.doStep(k * dt, dt)
            c.fmu.doStep(k * dt, dt)
            consumed.append(p.get("der(u)")[0])
        return np.array(us), np.array(consumed)
    finally:
        p.close()
        c.close()


def test_fmi3_input_polynomial_through_output_derivatives_equals_in_process():
    """hold_order = 3 through the FMI 3 FMUs: the controller declares
    maxOutputDerivativeOrder and gives u', u'', u''' at t_k (fmi3GetOutputDerivatives),
    the plant takes them as the inputs der(u), der(u,2), der(u,3) (FMI 3.0 has no
    fmi2SetRealInputDerivatives: input derivatives are variables whose derivative
    attribute names u^(m-1)), and the loop equals the in-process one -- as the FMI 2
    loop does (tests/test_par_rd_fmu.py, 1e-12) -- where the zero-order hold diverges."""
    from fmpy import read_model_description
    from fmus.native import is_native

    from sbcontrol_core.loop import run_closed_loop
    name = "rd-dirichlet"
    ex = example(name)
    paths = built3(name, 30)
    if not is_native(paths["controller_cs"]):
        pytest.skip("no C compiler: pythonfmu3's binary has no fmi3GetOutputDerivatives")
    cmd = read_model_description(str(paths["controller_cs"]))
    assert cmd.coSimulation.maxOutputDerivativeOrder == 8
    pmd = read_model_description(str(paths["plant_cs"]))
    pv = {v.name: v for v in pmd.modelVariables}
    below = pv["u"]
    for m in range(1, 9):                       # der(u,m) is the derivative of der(u,m-1)
        v = pv["der(u)" if m == 1 else f"der(u,{m})"]
        assert v.causality == "input" and v.derivative is below, m
        below = v
    assert pmd.derivatives == []                # input derivatives are no continuous states
    dt, K = 0.01, 100
    ref = run_closed_loop(ex, t_end=K * dt, dt=dt, M=30, params={"hold_order": 3})
    u3, consumed = _derivative_loop(paths, K, dt, 3)
    assert np.max(np.abs(u3 - ref.u[:, 0])) <= 1e-12
    assert not np.any(consumed)                 # each doStep consumed its derivatives
    u0, _ = _derivative_loop(paths, K, dt, 0)   # no derivatives set: zero-order hold
    assert np.max(np.abs(u0 - ref.u[:, 0])) > 1e-3


def test_fmi3_output_derivative_calls_follow_the_standard():
    """fmi3GetOutputDerivatives: one block per (reference, order) pair; equal to the
    core's control_hold; an input, order 0, a wrong nValues, the plant (no output
    derivatives) and a model-exchange instance are fmi3Error with a logged reason."""
    import ctypes as C

    from fmpy.fmi1 import FMICallException
    from fmus.native import is_native

    from sbcontrol_core.examples import resolve_parameters
    name = "rd-dirichlet"
    ex = example(name)
    paths = built3(name, 30)
    if not is_native(paths["controller_cs"]):
        pytest.skip("no C compiler")
    c = Instance3(paths["controller_cs"], "c3", params={"hold_order": 3, "hold_dt": 0.01})
    p = Instance3(paths["plant_cs"], "p3")
    try:
        x = p.get("x")
        c.set("x", x)
        u = c.get("u")
        vu, vx = c.var["u"].valueReference, c.var["x"].valueReference
        d = c.fmu.getOutputDerivatives([vu] * 4, [1, 2, 3, 4])
        core = ex.make_controller(resolve_parameters(ex, {"hold_order": 3, "hold_dt": 0.01}),
                                  30)
        expect = core.control_hold(0.0, np.zeros(0), x.reshape(1, 31), 0.01)
        assert u[0] == pytest.approx(expect[0], abs=1e-14)
        np.testing.assert_allclose(d, np.r_[expect[1:], 0.0], rtol=0, atol=1e-12)

        def status(inst, vrs, orders, n_values):
            vals = (C.c_double * max(n_values, 1))()
            try:
                inst.fmu.fmi3GetOutputDerivatives(
                    inst.fmu.component, (C.c_uint32 * len(vrs))(*vrs), len(vrs),
                    (C.c_int32 * len(vrs))(*orders), vals, n_values)
                return 0
            except FMICallException as exc:
                return exc.status

        for vrs, orders, n, why in (([vx], [1], 31, "continuous outputs only"),
                                    ([vu], [0], 1, "order >= 1"),
                                    ([vu, vu], [1, 2], 1, "nValues is 1")):
            assert status(c, vrs, orders, n) == 3, why
            c.fmu.reset()
            c.fmu.enterInitializationMode(startTime=0.0)
            c.set("hold_order", [3])
            c.fmu.exitInitializationMode()
        assert status(p, [p.var["x"].valueReference], [1], 31) == 3
        p.fmu.reset()                           # fmi3Error is sticky until fmi3Reset
        p.fmu.enterInitializationMode(startTime=0.0)
        p.fmu.exitInitializationMode()
    finally:
        c.close()
        p.close()


# ------------------------------------------------ scalar continuous states (item 8)
ME_CASES = [c for c in ALL if c[0] in ("fmu-dummy", REAL, "rd-dirichlet")]


@pytest.mark.parametrize("name,M", ME_CASES, ids=[c[0] for c in ME_CASES])
def test_model_exchange_states_are_counted_alike_by_every_rule(name, M):
    """FMI 3.0 counts the continuous states as the sum of the sizes of the variables the
    <ContinuousStateDerivative> elements reference (2.3, fmi3GetNumberOfContinuousStates);
    FMIL (so pyfmi) counts the elements themselves.  The ME plant declares one scalar
    state s_i per entry, so both counts, the binary's fmi3GetNumberOfContinuousStates and
    the core's continuous_state() agree, and s_i is entry i of fmi3GetContinuousStates."""
    import xml.etree.ElementTree as ET
    import zipfile
    from ctypes import byref, c_double, c_size_t

    from fmpy import extract
    from fmpy.fmi3 import FMU3Model

    from sbcontrol_core.examples import resolve_parameters
    path = built3(name, M).get("plant_me")
    if path is None:
        pytest.skip(f"{name}: no model-exchange plant")
    root = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
    var = {int(v.get("valueReference")): v for v in root.find("ModelVariables")}
    elements = root.find("ModelStructure").findall("ContinuousStateDerivative")
    size = [int(np.prod([int(d.get("start")) for d in var[int(e.get("valueReference"))]
                         .findall("Dimension")])) for e in elements]
    states = [var[int(var[int(e.get("valueReference"))].get("derivative"))] for e in elements]
    ex = example(name)
    n_core = np.asarray(ex.make_plant(resolve_parameters(ex)).continuous_state()).size
    assert len(elements) == sum(size) == n_core > 0          # FMIL's rule = FMI 3.0's
    assert [s.get("name") for s in states] == [f"s_{i + 1}" for i in range(n_core)]
    fmu = FMU3Model(guid=root.get("instantiationToken"), unzipDirectory=extract(str(path)),
                    modelIdentifier=root.find("ModelExchange").get("modelIdentifier"),
                    instanceName="me")
    fmu.instantiate()
    try:
        vrs = [int(s.get("valueReference")) for s in states]
        fmu.enterInitializationMode(startTime=0.0)
        start = fmu.getFloat64(vrs)
        fmu.setFloat64([vrs[-1]], [start[-1] + 0.5])          # a start value of s_n
        fmu.exitInitializationMode()
        n = c_size_t()
        fmu.fmi3GetNumberOfContinuousStates(fmu.component, byref(n))
        assert n.value == n_core
        x = (c_double * n_core)()
        fmu.getContinuousStates(x, n_core)
        np.testing.assert_array_equal(fmu.getFloat64(vrs), list(x))
        assert x[-1] == start[-1] + 0.5 and list(x[:-1]) == start[:-1]
    finally:
        fmu.terminate()
        fmu.freeInstance()
