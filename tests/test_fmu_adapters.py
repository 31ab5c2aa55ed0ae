"""FMI 2 plant/controller FMUs: interface, validation, state, reset, instances, errors."""
from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from fmu_support import REAL, Instance, built, example, has_example, tmpdir

CASES = [("fmu-dummy", 10)] + ([(REAL, 30)] if has_example(REAL) else []) + \
    ([("automatica2023", 30)] if has_example("automatica2023") else [])   # hyperbolic pair (M as test_fmu_cosim: one build)
IDS = [c[0] for c in CASES]


@pytest.fixture(params=CASES, ids=IDS, scope="module")
def case(request):
    name, M = request.param
    return name, M, example(name), built(name, M)


def _close(a, b):
    """FMU vs a separately constructed core object.  Not bit for bit: two
    constructions of a parabolic plant differ by ~3e-16 (scipy barycentric weights
    summed in random order) and the csl2024 controller amplifies that to ~1e-9;
    same-instance checks are exact."""
    np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)


def _tight(a, b):
    """Another instance (fresh construction) of the same FMU: equal up to the
    core's construction rounding (~1e-16)."""
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)


def _md_root(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _core(ex, M):
    from sbcontrol_core.examples import resolve_parameters
    values = resolve_parameters(ex)
    return ex.make_plant(values), ex.make_controller(values, M)


def test_real_example_is_tested():
    assert has_example(REAL), "csl2024 must exist: the FMU tests run on it"


def test_fmpy_validate_no_problems(case):
    from fmpy.validation import validate_fmu
    for role, path in case[3].items():
        problems = validate_fmu(str(path))
        assert problems == [], f"{role}: {problems}"
    # and the command line tool says so too
    out = subprocess.run([sys.executable, "-m", "fmpy", "validate", str(case[3]["plant"])],
                         capture_output=True, text=True)
    assert "No problems found" in out.stdout, out.stdout + out.stderr


def test_variable_interface(case):
    name, M, ex, paths = case
    plant, ctrl = _core(ex, M)
    root = _md_root(paths["plant"])
    assert root.get("variableNamingConvention") == "structured"
    assert root.get("generationDateAndTime") is None
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    de = root.find("DefaultExperiment")
    assert float(de.get("stopTime")) == ex.t_end and float(de.get("stepSize")) == ex.dt
    svs = {sv.get("name"): sv for sv in root.iter("ScalarVariable")}
    inputs = [n for n, sv in svs.items() if sv.get("causality") == "input"]
    outputs = [n for n, sv in svs.items() if sv.get("causality") == "output"]
    assert inputs == (["u"] if plant.n_u == 1 else [f"u[{i + 1}]" for i in range(plant.n_u)])
    out = plant.outputs(M)
    n_w = len(out["w"])
    xs = [f"x[{j}]" for j in range(M + 1)] if plant.n_x == 1 else \
        [f"x[{i + 1},{j}]" for i in range(plant.n_x) for j in range(M + 1)]
    ys = ["y"] if len(out["y"]) == 1 else [f"y[{i + 1}]" for i in range(len(out["y"]))]
    assert outputs[:n_w + len(xs) + len(ys) + 1] == \
        [f"w[{i + 1}]" for i in range(n_w)] + xs + ys + ["x_inf"]
    for n in outputs:
        assert svs[n].get("initial") == "exact"
        assert svs[n].find("Real").get("start") is not None
    # descriptions state the z of every sample; start values are the t = 0 outputs
    assert f"z = {M}/{M} = 1" in svs[xs[-1]].get("description")
    assert f"z = 0/{M} = 0" in svs[xs[0]].get("description")
    starts = np.array([float(svs[n].find("Real").get("start")) for n in xs])
    np.testing.assert_allclose(starts, np.asarray(out["x"]).ravel(), rtol=1e-7, atol=1e-9)
    # parameters of the plant side, vector parameters as name[1..s]
    params = [n for n, sv in svs.items() if sv.get("causality") == "parameter"]
    expect = []
    for p in ex.parameters:
        if p.target in ("plant", "both"):
            expect += [f"{p.name}[{i + 1}]" for i in range(p.size)] if p.size else [p.name]
    assert params == expect
    # no direct feedthrough in the plant, units are declared
    for unk in root.find("ModelStructure").find("Outputs"):
        assert unk.get("dependencies") == ""
    declared = {u.get("name") for u in root.iter("Unit")}
    used = {r.get("unit") for r in root.iter("Real") if r.get("unit")}
    assert used <= declared
    croot = _md_root(paths["controller"])
    csv = {sv.get("name"): sv for sv in croot.iter("ScalarVariable")}
    assert [n for n, sv in csv.items() if sv.get("causality") == "input"] == \
        [f"w[{i + 1}]" for i in range(n_w)] + xs
    assert [n for n, sv in csv.items() if sv.get("causality") == "output"] == inputs
    u_start = float(csv[inputs[0]].find("Real").get("start"))
    assert u_start == pytest.approx(float(ctrl.control(0.0, out["w"], out["x"])[0]), rel=1e-7)


def test_build_is_reproducible(case):
    from fmus.build import build_example
    from fmu_support import build_kwargs
    name, M, _, paths = case
    again = build_example(name, M, tmpdir(), **build_kwargs(name))
    for role in paths:
        with zipfile.ZipFile(paths[role]) as a, zipfile.ZipFile(again[role]) as b:
            assert a.read("modelDescription.xml") == b.read("modelDescription.xml")


def _set_u(inst, value):
    """Set every plant input (``u`` or ``u[1..m]``) to ``value``."""
    names = inst.names("input")
    inst.set(names, [value] * len(names))


def _run(inst, u_seq, t0, dt, outs):
    rows = []
    for k, u in enumerate(u_seq):
        _set_u(inst, u)
        assert inst.step(t0 + k * dt, dt) == 0
        rows.append(inst.get(outs))
    return np.array(rows)


def test_plant_matches_core_and_state_roundtrip(case):
    name, M, ex, paths = case
    plant_core, _ = _core(ex, M)
    p = Instance(paths["plant"], "p")
    try:
        outs = p.names("output")
        dt = ex.dt
        u_seq = [0.3, -0.2, 0.1, 0.05]
        ref = []
        for u in u_seq:
            plant_core.step(np.full(plant_core.n_u, u), dt)
            o = plant_core.outputs(M)
            ref.append(np.concatenate([o["w"], np.ravel(o["x"]), o["y"], [o["x_inf"]]]))
        got = _run(p, u_seq, 0.0, dt, outs)
        _close(got[:, :len(ref[0])], np.array(ref))
        # snapshot -> step -> restore -> step: bit for bit
        state = p.fmu.getFMUstate()
        blob = p.fmu.serializeFMUstate(state)
        first = _run(p, [0.4, -0.3, 0.2], 4 * dt, dt, outs)
        p.fmu.setFMUstate(state)
        second = _run(p, [0.4, -0.3, 0.2], 4 * dt, dt, outs)
        np.testing.assert_array_equal(first, second)
        # the serialized state restores the whole core into a fresh instance
        q = Instance(paths["plant"], "q")
        try:
            q.fmu.setFMUstate(q.fmu.deSerializeFMUstate(blob))
            _tight(_run(q, [0.4, -0.3, 0.2], 4 * dt, dt, outs), first)
        finally:
            q.close()
        p.fmu.freeFMUstate(state)
    finally:
        p.close()


def test_reset_restores_initial_state_and_parameters(case):
    name, M, ex, paths = case
    p = Instance(paths["plant"], "p")
    try:
        outs = p.names("output")
        y0 = p.get(outs)
        _run(p, [0.5, 0.5, 0.5], 0.0, ex.dt, outs)
        assert not np.array_equal(p.get(outs), y0)
        p.fmu.reset()
        p.start()
        _tight(p.get(outs), y0)
        _tight(_run(p, [0.5], 0.0, ex.dt, outs)[0], _run_fresh(paths["plant"], ex.dt, outs))
    finally:
        p.close()


def _run_fresh(path, dt, outs):
    q = Instance(path, "fresh")
    try:
        return _run(q, [0.5], 0.0, dt, outs)[0]
    finally:
        q.close()


def test_two_instances_are_independent(case):
    name, M, ex, paths = case
    a, b = Instance(paths["plant"], "a"), Instance(paths["plant"], "b")
    try:
        outs = a.names("output")
        ra = _run(a, [0.3, 0.3], 0.0, ex.dt, outs)
        rb = _run(b, [-0.3, -0.3], 0.0, ex.dt, outs)
        ra2 = _run(a, [0.3], 2 * ex.dt, ex.dt, outs)
        c = Instance(paths["plant"], "c")
        try:
            rc = _run(c, [0.3, 0.3, 0.3], 0.0, ex.dt, outs)
        finally:
            c.close()
        _close(np.vstack([ra, ra2]), rc)
        assert not np.array_equal(ra, rb)
    finally:
        a.close()
        b.close()


def test_controller_semantics(case):
    name, M, ex, paths = case
    plant_core, ctrl_core = _core(ex, M)
    c = Instance(paths["controller"], "c")
    try:
        ins, u_name = c.names("input"), c.names("output")
        o = plant_core.outputs(M)
        meas = np.concatenate([o["w"], np.ravel(o["x"])])
        c.set(ins, meas)
        u0 = c.get(u_name)
        _close(u0, ctrl_core.control(0.0, o["w"], o["x"]))
        # held over the step (any step size), recomputed when inputs change
        assert c.step(0.0, 0.0123) == 0
        np.testing.assert_array_equal(c.get(u_name), u0)
        c.set(ins, 0.5 * meas)
        u1 = c.get(u_name)
        ref = ctrl_core.control(0.0123, 0.5 * o["w"], 0.5 * np.asarray(o["x"]))
        _close(u1, ref)
        # controller state roundtrip
        st = c.fmu.getFMUstate()
        c.set(ins, 0.25 * meas)
        u2 = c.get(u_name)
        c.fmu.setFMUstate(st)
        c.set(ins, 0.25 * meas)
        np.testing.assert_array_equal(c.get(u_name), u2)
    finally:
        c.close()


def test_nan_input_is_discarded_with_log_and_instance_survives(case):
    name, M, ex, paths = case
    p = Instance(paths["plant"], "p")
    try:
        outs = p.names("output")
        before = p.get(outs)
        for bad in (float("nan"), float("inf")):
            _set_u(p, bad)
            status = p.step(0.0, ex.dt)
            assert status in (2, 3), status          # fmi2Discard / fmi2Error, no crash
            # the reason is logged with the status the step returns
            assert any(s == status and "not finite" in m for s, _, m in p.messages)
            np.testing.assert_array_equal(p.get(outs), before)   # state unchanged
        _set_u(p, 0.1)
        assert p.step(0.0, ex.dt) == 0                # still usable
        assert np.all(np.isfinite(p.get(outs)))
    finally:
        p.close()
    c = Instance(paths["controller"], "c")
    try:
        ins = c.names("input")
        c.set(ins[:1], [float("nan")])
        assert np.isnan(c.get(c.names("output"))).all()
        assert c.step(0.0, ex.dt) in (2, 3)
        assert any(s >= 3 for s, _, _ in c.messages)
    finally:
        c.close()


def _raw(inst, fname, *args):
    """Status of a raw FMI call (fmpy raises on error statuses)."""
    return inst.inst.raw(fname)(inst.fmu.component, *args)


def test_bad_calls_return_fmi2Error_with_a_log_and_reset_recovers(case):
    """Setting an output or reading an unknown value reference is fmi2Error with the
    reason logged (FMI 2.0 2.1.3: the instance is then in error until fmi2Reset or
    fmi2SetFMUstate); after fmi2Reset it runs again.  Never fmi2Fatal, never a crash."""
    from ctypes import c_double, c_uint
    name, M, ex, paths = case
    p = Instance(paths["plant"], "p")
    try:
        n_before = len(p.messages)
        vr = (c_uint * 1)(p.vr["x_inf"])
        val = (c_double * 1)(3.0)
        assert _raw(p, "fmi2SetReal", vr, 1, val) == 3           # outputs cannot be set
        p.fmu.reset()
        p.start()
        bad = (c_uint * 1)(10 ** 6)
        assert _raw(p, "fmi2GetReal", bad, 1, val) == 3          # unknown value reference
        assert sum(s >= 3 for s, _, _ in p.messages[n_before:]) >= 2
        assert any("x_inf" in m for _, _, m in p.messages[n_before:]), p.messages
        p.fmu.reset()
        p.start()
        _set_u(p, 0.0)
        assert p.step(0.0, ex.dt) == 0
    finally:
        p.close()


def test_failing_core_call_is_logged_and_reset_recovers():
    """A core exception (not a rejected input) puts the instance in error: every
    doStep returns fmi2Discard with a log until fmi2Reset; the host never crashes."""
    from fmu_dummy_example import DummyPlant
    p = Instance(built("fmu-dummy", 10)["plant"], "p")
    try:
        _set_u(p, DummyPlant.POISON)
        assert p.step(0.0, 0.01) in (2, 3)
        assert any(s >= 3 and "simulated internal failure" in m and "Traceback" in m
                   for s, _, m in p.messages), p.messages
        _set_u(p, 0.0)
        assert p.step(0.0, 0.01) in (2, 3)              # sticky until reset
        p.fmu.reset()
        p.start()
        _set_u(p, 0.0)
        assert p.step(0.0, 0.01) == 0
    finally:
        p.close()


def _invalid_parameter(ex):
    for prm in ex.parameters:
        if prm.target in ("plant", "both") and np.isfinite(prm.upper):
            return prm.name if not prm.size else f"{prm.name}[1]", prm.upper + 1
    for prm in ex.parameters:
        if prm.target in ("plant", "both") and not prm.size:
            return prm.name, float("nan")
    return None


def test_invalid_parameter_is_rejected_at_set_with_a_log(case):
    """A parameter value outside its declared range (or NaN) is rejected when it is set:
    logged as an error naming it, the value keeps its default, the instance runs; the
    range is declared as min/max in the modelDescription."""
    name, M, ex, paths = case
    bad = _invalid_parameter(ex)
    assert bad is not None
    from ctypes import c_double, c_int, c_uint
    p = Instance(paths["plant"], "p", start=False)
    try:
        p.fmu.setupExperiment(startTime=0.0)
        vr = (c_uint * 1)(p.vr[bad[0]])
        if p.md_var(bad[0]).type == "Real":
            status = _raw(p, "fmi2SetReal", vr, 1, (c_double * 1)(bad[1]))
        else:
            status = _raw(p, "fmi2SetInteger", vr, 1, (c_int * 1)(int(bad[1])))
        assert status == 3                                      # fmi2Error at the set
        assert any(s >= 3 and bad[0] in m and "rejected" in m for s, _, m in p.messages), \
            p.messages
        p.fmu.reset()
        p.start()
        _set_u(p, 0.0)
        assert p.step(0.0, ex.dt) == 0
    finally:
        p.close()
    root = _md_root(paths["plant"])
    ranged = [prm for prm in ex.parameters if prm.target in ("plant", "both")
              and (np.isfinite(prm.lower) or np.isfinite(prm.upper))]
    for prm in ranged:
        var_name = prm.name if not prm.size else f"{prm.name}[1]"
        sv = next(v for v in root.iter("ScalarVariable") if v.get("name") == var_name)
        node = sv.find("Real") if sv.find("Real") is not None else sv.find("Integer")
        if np.isfinite(prm.upper):
            assert float(node.get("max")) == prm.upper, var_name
        if np.isfinite(prm.lower):
            assert float(node.get("min")) == prm.lower, var_name
    assert root.find("CoSimulation").get("needsExecutionTool") == "false"


def test_parameters_reach_the_core(case):
    name, M, ex, paths = case
    from sbcontrol_core.examples import resolve_parameters
    prm = next(q for q in ex.parameters if q.target in ("plant", "both") and q.size)
    new = tuple(0.5 * v for v in prm.default)
    p = Instance(paths["plant"], "p", start=False)
    try:
        p.start({f"{prm.name}[{i + 1}]": v for i, v in enumerate(new)})
        core = ex.make_plant(resolve_parameters(ex, {prm.name: new}))
        w_ref = np.asarray(core.outputs(M)["w"])
        w = p.get([f"w[{i + 1}]" for i in range(w_ref.size)])
        np.testing.assert_array_equal(w, w_ref)
        _close(p.get(p.names("output")), _outputs_vector(core, M))
    finally:
        p.close()


def _outputs_vector(core, M):
    o = core.outputs(M)
    parts = [o["w"], np.ravel(o["x"]), o["y"], [o["x_inf"]]]
    if "eta" in o:
        parts.append(np.ravel(o["eta"]))
    return np.concatenate([np.asarray(v, dtype=float).ravel() for v in parts])


def test_plant_and_controller_fmus_share_a_process():
    """Different FMUs (examples, roles, M) in one interpreter do not clash,
    also after the first FMU's unzip folder is gone."""
    cases = list(CASES)
    insts = []
    try:
        for name, M in cases:
            paths = built(name, M)
            insts.append((name, M, Instance(paths["plant"], f"{name}-p"),
                          Instance(paths["controller"], f"{name}-c")))
        for name, M, p, c in insts:
            ex = example(name)
            plant_core, ctrl_core = _core(ex, M)
            o = plant_core.outputs(M)
            _close(p.get(p.names("output"))[:len(o["w"])], o["w"])
            c.set(c.names("input"), np.concatenate([o["w"], np.ravel(o["x"])]))
            _close(c.get(c.names("output")), ctrl_core.control(0.0, o["w"], o["x"]))
            assert len(c.names("input")) == len(o["w"]) + np.size(o["x"])
    finally:
        for _, _, p, c in insts:
            p.close()
            c.close()


@pytest.mark.parametrize("name, M", [c for c in CASES if c[0] != "fmu-dummy"], ids=IDS[1:])
def test_fmu_runs_its_bundled_code_in_a_fresh_process(tmp_path, name, M):
    """In a process without sbcontrol imported, the FMU imports its own bundled
    copy of the core (resources/), runs, and removing the first FMU's folder does
    not break a second FMU loaded afterwards.  The hyperbolic controller never waits
    for a kernel solve: its kernel is bundled (resources/.../examples/data), so with an
    empty kernel cache it instantiates and writes nothing to the cache; nor for numba:
    the cache compiled at build time is bundled (resources/sbcontrol_core/_numba_cache),
    so the fresh process loads every compiled function and compiles none (numba's cache
    log, NUMBA_DEBUG_CACHE=1: loads, no save), also those of the parabolic controller's
    generated Taylor recurrence, whose module the core writes into the (empty) user cache."""
    import os
    import zipfile
    paths = built(name, M)
    dummy = built("fmu-dummy", 10)
    if name == "automatica2023":
        names = zipfile.ZipFile(paths["controller"]).namelist()
        assert any(n.startswith("resources/sbcontrol_core/examples/data/automatica2023_kernel_N")
                   and n.endswith(".npz") for n in names), names
    cache = tmp_path / "empty_cache"
    cache.mkdir()
    script = f"""
import shutil, sys
from fmpy import simulate_fmu, extract
d1 = extract({str(paths['plant'])!r})
r = simulate_fmu(d1, stop_time=0.01, output_interval=0.005, fmi_type='CoSimulation')
mod = sys.modules['sbcontrol_core']
assert mod.__file__.startswith(str(d1)), mod.__file__
shutil.rmtree(d1)
r2 = simulate_fmu({str(paths['controller'])!r}, stop_time=0.01, output_interval=0.005)
r3 = simulate_fmu({str(dummy['plant'])!r}, stop_time=0.02, output_interval=0.01)
print('OK', len(r), len(r2), len(r3), flush=True)
import os
sys.stdout.flush()
os._exit(0)   # skip pythonfmu 0.7.0's rare teardown abort (README, known limits)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=str(tmpdir()), timeout=300,
                         env={**os.environ, "SBCONTROL_CACHE": str(cache),
                              "NUMBA_DEBUG_CACHE": "1"})
    assert out.returncode == 0 and "OK" in out.stdout, out.stdout[-2000:] + out.stderr[-2000:]
    kept = sorted(p.relative_to(cache).as_posix() for p in cache.rglob("*") if p.is_file())
    assert not any(k.endswith(".npz") for k in kept), "an FMU solved a kernel: " + str(kept)
    generated = [k for k in kept if k.startswith("parabolic/sbcontrol_taylor_")]
    assert len(generated) == (1 if name == REAL else 0), kept      # csl2024: one tape
    log = out.stdout + out.stderr
    assert "[cache] index loaded from" in log and "/_numba_cache/" not in log, log[-2000:]
    assert "[cache] data saved" not in log, [ln for ln in log.splitlines() if "saved" in ln]


def test_binding_rejects_out_of_range_parameters_without_storing_them():
    """The binding (pythonfmu-free) keeps the previous value of a rejected parameter."""
    from fmus.binding import ERROR, OK, make_binding
    from fmus.naming import layout_from_plant
    from sbcontrol_core.examples import resolve_parameters
    ex = example(REAL)
    values = resolve_parameters(ex)
    lay = layout_from_plant(ex.make_plant(values), 30, ex.make_controller(values, 30)).to_dict()
    logs = []
    b = make_binding(REAL, ex.module, "plant", 30, lay, lambda m, s: logs.append((s, m)))
    g = b.group("N_plant")
    before = b.values.copy()
    assert b.set([g.start], [1e6], want_real=False) == ERROR
    assert b.set([g.start], [float("nan")], want_real=False) == ERROR
    np.testing.assert_array_equal(b.values, before)
    assert sum("N_plant" in m for _, m in logs) == 2
    assert b.set([g.start], [24], want_real=False) == OK
    assert b.values[g.start] == 24


def test_input_start_values_in_the_xml_are_the_fmus_own():
    """The modelDescription rounds start values (a machine-independent GUID); the inputs'
    internal start values are those rounded numbers, so an importer that applies the XML
    starts gets exactly the FMU's own initial inputs."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    for role, path in built(REAL, 30).items():
        md = read_model_description(str(path))
        inputs = [v for v in md.modelVariables if v.causality == "input"]
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=role)
        f.instantiate()
        try:
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            got = f.getReal([v.valueReference for v in inputs])
            assert got == [float(v.start) for v in inputs], role
            assert any(float(v.start) != 0.0 for v in inputs), role     # not vacuous
            f.exitInitializationMode()
        finally:
            f.terminate()
            f.freeInstance()


@pytest.mark.parametrize("name,hold_order,fit,misfit", [
    ("automatica2023-regulation", None, (2e-3, 1e-3), (1.5e-3, 4e-3)),   # observer_dt
    ("rd-dirichlet", 3, (1e-3,), (2e-3,)),          # hold_dt of an input polynomial
    ("rd-dirichlet", 0, (1e-3, 2e-3), ()),          # no polynomial: hold_dt is not used
])
def test_a_master_step_that_does_not_fit_a_step_parameter_is_logged(name, hold_order, fit,
                                                                    misfit):
    """The controller FMU says when the master's communication step breaks the rule of
    one of its step parameters (observer_dt a multiple of it; hold_dt equal to it where an
    input polynomial is given; Sampling), once per parameter whatever the master's step
    sizes do next, and steps on; a fitting step logs nothing (docs/sampling.md §1)."""
    from fmus.binding import OK, WARNING, make_binding
    from fmus.naming import layout_from_plant
    from sbcontrol_core.examples import resolve_parameters
    ex = example(name)
    values = resolve_parameters(ex)
    lay = layout_from_plant(ex.make_plant(values), 20, ex.make_controller(values, 20)).to_dict()
    logs = []
    b = make_binding(name, ex.module, "controller", 20, lay, lambda m, s: logs.append((s, m)))
    if hold_order is not None:
        g = b.group("hold_order")
        assert b.set([g.start], [hold_order], want_real=False) == OK
    assert b.setup_experiment(0.0) == OK and b.exit_initialization() == OK
    t = 0.0
    for h in fit + misfit + misfit:
        assert b.do_step(t, h) == OK
        t += h
    warned = [m for s, m in logs if s == WARNING and "master's communication step" in m]
    assert len(warned) == min(1, len(misfit)), logs
    for h, m in zip(misfit, warned):                 # the first misfit is the one reported
        assert f"step {h:g} s does not fit" in m and ("observer_dt" in m or "hold_dt" in m), m
