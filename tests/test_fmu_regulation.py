"""The three FMUs of automatica2023-regulation (issue 9, item 6): plant (u, d in), the
output-feedback regulator (eta, r in; u and its estimates out), the signal source
(r, d out); the three-FMU loop against the in-process loop, FMU state, any master step,
the SSP through libcosim against a Jacobi-master emulation built from the core objects."""
from __future__ import annotations

import zipfile

import numpy as np
import pytest

from fmu_support import Instance, built, example, fmu_dir, has_example, tmpdir

NAME = "automatica2023-regulation"
M = 50
DT = 2e-3
pytestmark = pytest.mark.skipif(not has_example(NAME), reason="regulation example missing")


def _names(md, causality):
    return [v.name for v in md.modelVariables if v.causality == causality]


def _mds():
    from fmpy import read_model_description
    return {r: read_model_description(str(p)) for r, p in built(NAME, M).items()}


def _vec(name, n):
    return [f"{name}[{i + 1}]" for i in range(n)]


def _x(name):
    return [f"{name}[{i + 1},{j}]" for i in range(4) for j in range(M + 1)]


def test_three_fmus_with_exactly_the_interface_of_the_issue():
    mds = _mds()
    assert set(mds) == {"plant", "controller", "signals"}
    assert _names(mds["plant"], "input") == ["u[1]", "u[2]", "d"]
    assert _names(mds["plant"], "output") == (_vec("w", 3) + _x("x") + ["y[1]", "y[2]", "x_inf"]
                                              + ["eta[1]", "eta[2]"])
    assert _names(mds["controller"], "input") == ["eta[1]", "eta[2]", "r[1]", "r[2]"]
    assert _names(mds["controller"], "output") == (["u[1]", "u[2]"] + _vec("w_hat", 3)
                                                   + ["d_hat"] + _vec("v_hat", 2) + _x("x_hat"))
    assert _names(mds["signals"], "input") == []
    assert _names(mds["signals"], "output") == ["r[1]", "r[2]", "d"]
    assert _names(mds["signals"], "parameter") == ["v0[1]", "v0[2]", "v0[3]", "d_step_time",
                                                   "d_step_value"]
    # the plant reads no signal-model parameter (d comes in), the controller no v0 (r comes in)
    assert not {"v0[1]", "d_step_time", "feedback"} & set(_names(mds["plant"], "parameter"))
    assert not {"v0[1]", "d_step_time", "feedback"} & set(_names(mds["controller"], "parameter"))


def test_fmpy_validates_the_three_fmus():
    from fmpy.validation import validate_fmu
    for role, path in built(NAME, M).items():
        assert validate_fmu(str(path)) == [], role


def _run_both(**kw):
    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.loop import run_closed_loop
    ex = example(NAME)
    built(NAME, M)
    ref = run_closed_loop(ex, M=M, **kw)
    res = run_fmu_closed_loop(ex, M=M, fmu_dir=fmu_dir(NAME, M), **kw)
    ca, cb = ref.columns(), res.columns()
    assert list(ca) == list(cb)
    return ref, res, {k: float(np.max(np.abs(ca[k] - cb[k]))) for k in ca}


def test_three_fmu_loop_equals_the_in_process_loop():
    """signals -> plant.d, controller.r; plant.eta -> controller; controller.u -> plant:
    every result column (e_wo, e_x from the controller's monitoring outputs) <= 1e-9."""
    ref, res, diffs = _run_both(t_end=0.2, dt=DT)
    assert res.settings["mode"] == "fmu" and set(res.settings["fmus"]) == {"plant", "controller",
                                                                          "signals"}
    assert max(diffs.values()) <= 1e-9, diffs
    assert np.all(np.isfinite(res.diagnostics["e_wo"])) and np.all(np.isfinite(res.diagnostics["e_x"]))
    # the estimates are really the observer's: e_wo(0) = |w_o(0) - 0| with w_o = (v3, w)
    assert abs(res.diagnostics["e_wo"][0] - np.linalg.norm([0.25, 0.0, 0.1, -0.2])) < 1e-12


def test_three_fmu_loop_equals_the_in_process_loop_across_a_disturbance_step():
    """The in-process plant samples and holds d like the FMU master delivers it, so a
    piecewise-constant disturbance with a step gives the same numbers through the FMUs."""
    _, res, diffs = _run_both(t_end=0.2, dt=DT, params={"d_step_time": 0.1,
                                                         "d_step_value": -0.2})
    assert max(diffs.values()) <= 1e-9, diffs


def test_master_step_1ms_accepted_by_all_three():
    """dt = 1e-3 with the observer step and the plant sub-step set to 2e-3 explicitly (an
    integer multiple of the sample time: accepted): still the in-process numbers, the
    controller holds u between its samples."""
    ref, res, diffs = _run_both(t_end=0.06, dt=1e-3, params={"observer_dt": 2e-3,
                                                              "plant_h": 2e-3})
    assert res.time.size == 61
    assert max(diffs.values()) <= 1e-9, diffs
    # sample and hold on the observer grid: u changes at most every second master step
    du = np.abs(np.diff(res.u, axis=0)).max(axis=1)
    assert np.all(du[0::2] == 0.0) and np.all(du[1::2] > 0.0)


def test_master_step_is_the_sample_time():
    """dt = 1e-3 and nothing else set: the sample time owns every internal step (the
    observer samples at every communication point, the plant resolves 1e-3), through the
    FMUs as in-process (issue 15, item 1)."""
    ref, res, diffs = _run_both(t_end=0.03, dt=1e-3)
    assert max(diffs.values()) <= 1e-9, diffs
    for key in ("observer_dt", "plant_h", "dtau"):
        assert res.settings["params"][key] == 1e-3 and ref.settings["params"][key] == 1e-3
    du = np.abs(np.diff(res.u, axis=0)).max(axis=1)
    assert np.all(du > 0.0)


def test_state_feedback_is_rejected_in_the_fmu_loop():
    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.base import SbcontrolError
    with pytest.raises(SbcontrolError, match="feedback"):
        run_fmu_closed_loop(example(NAME), M=M, t_end=0.01, dt=DT, fmu_dir=fmu_dir(NAME, M),
                            params={"feedback": "state"})


def _drive_controller(c, eta, r, k0, k1):
    """Gauss-Seidel use of the controller FMU alone on recorded eta, r; all outputs."""
    outs = []
    out_names = c.names("output")
    for k in range(k0, k1):
        c.set(["eta[1]", "eta[2]", "r[1]", "r[2]"], np.concatenate([eta[k], r[k]]))
        outs.append(c.get(out_names))
        assert c.step(k * DT, DT) == 0
    return np.array(outs)


def _recorded_measurements(n):
    from sbcontrol_core.examples import automatica2023_regulation as R
    from sbcontrol_core.examples import resolve_parameters
    from sbcontrol_core.loop import CoreIO
    params = resolve_parameters(example(NAME))
    io = CoreIO(R.make_plant(params), R.make_controller(params, M), M)
    src = R.signal_source(params)
    eta, r = [], []
    for k in range(n):
        out = io.outputs()
        eta.append(out.eta)
        r.append(src.r(k * DT))
        io.step(k * DT, io.control(k * DT, out), DT)
    return np.array(eta), np.array(r)


def test_controller_state_save_restore_is_bit_for_bit():
    """Saved after the retarded observer and its buffers are active (t = 0.9 s >
    Delta_2^- + Delta_1^+ ~ 0.76 s), serialized, restored into the same and into a fresh
    instance: the next 100 samples of every output are identical bits."""
    n0, n1 = 450, 550
    eta, r = _recorded_measurements(n1)
    path = built(NAME, M)["controller"]
    c = Instance(path, "ctrl_a")
    try:
        _drive_controller(c, eta, r, 0, n0)
        state = c.fmu.getFMUstate()
        blob = c.fmu.serializeFMUstate(state)
        first = _drive_controller(c, eta, r, n0, n1)
        c.fmu.setFMUstate(state)
        again = _drive_controller(c, eta, r, n0, n1)
        c.fmu.freeFMUstate(state)
    finally:
        c.close()
    assert np.all(np.isfinite(first))
    assert np.array_equal(first, again)
    d = Instance(path, "ctrl_b")
    try:
        d.fmu.setFMUstate(d.fmu.deSerializeFMUstate(blob))
        fresh = _drive_controller(d, eta, r, n0, n1)
    finally:
        d.close()
    assert np.array_equal(first, fresh)
    # the state matters: another measurement history (eta + 1e-3) gives other numbers
    e = Instance(path, "ctrl_c")
    try:
        _drive_controller(e, eta + 1e-3, r, 0, n0)
        other = _drive_controller(e, eta, r, n0, n0 + 5)
    finally:
        e.close()
    assert np.max(np.abs(other - first[:5])) > 1e-6


def test_controller_re_evaluation_at_the_same_instant_starts_from_the_same_state():
    """A host reading u before setting the new inputs (Jacobi masters) must get, after
    setting them, exactly what a Gauss-Seidel host gets."""
    eta, r = _recorded_measurements(60)
    path = built(NAME, M)["controller"]
    gs, jac = Instance(path, "ctrl_gs"), Instance(path, "ctrl_jac")
    try:
        a = _drive_controller(gs, eta, r, 0, 60)
        rows = []
        names = jac.names("output")
        for k in range(60):
            jac.get(names)                     # stale read with the inputs of t_{k-1}
            jac.set(["eta[1]", "eta[2]", "r[1]", "r[2]"], np.concatenate([eta[k], r[k]]))
            rows.append(jac.get(names))
            assert jac.step(k * DT, DT) == 0
    finally:
        gs.close()
        jac.close()
    assert np.array_equal(a, np.array(rows))


def test_controller_numbers_do_not_depend_on_reads_before_the_step():
    """Jacobi use (outputs read with the old inputs, new inputs set, doStep): a master
    that does not read again before doStep (the controller evaluates there) gets the
    numbers of one that does.  The stale read evaluates at the FMU's time (the master's
    previous point plus the step); the re-evaluation on the new inputs must start from
    the state before it, which the binding recognises by the same t.  doStep evaluated
    at its currentCommunicationPoint k dt, which differs from (k-1) dt + dt in the last
    bit at k = 10, 14, 19, ...: there the stale evaluation stayed in the observer (found
    with pyfmi's Master, which reads every output after the exchange, against an fmpy
    replay that did not: w 8e-16 apart at t = 0.322 s, 4.9e-4 by t = 1 s)."""
    n = 200
    eta, r = _recorded_measurements(n + 1)
    path = built(NAME, M)["controller"]
    reading, blind = Instance(path, "ctrl_read"), Instance(path, "ctrl_blind")
    names = ["eta[1]", "eta[2]", "r[1]", "r[2]"]
    try:
        outs = reading.names("output")
        for k in range(n):
            for c in (reading, blind):
                c.get(outs)             # Jacobi: outputs read before the new inputs
                c.set(names, np.concatenate([eta[k], r[k]]))
            reading.get(outs)
            for c in (reading, blind):
                assert c.step(k * DT, DT) == 0
        last = []
        for c in (reading, blind):
            c.set(names, np.concatenate([eta[n], r[n]]))
            last.append(c.get(outs))
    finally:
        reading.close()
        blind.close()
    assert np.all(np.isfinite(last[0]))
    assert np.array_equal(last[0], last[1])


def _jacobi_emulation(K):
    """libcosim's fixed-step (Jacobi) master from the core objects: after each step every
    FMU's outputs are read (the controller is evaluated at t_{k+1} on the inputs of t_k),
    then transferred to the inputs (the controller re-evaluates t_{k+1} on them from the
    same state); the plant steps with u and d read after the previous step."""
    from sbcontrol_core.examples import automatica2023_regulation as R
    from sbcontrol_core.examples import resolve_parameters
    params = resolve_parameters(example(NAME))
    plant, ctrl, src = R.make_plant(params), R._make_regulator_fmu(params, M), R.signal_source(params)
    eta, r = plant.outputs(M)["eta"], src.r(0.0)
    u = ctrl.control_measured(0.0, eta, r)
    rows = []
    for k in range(K):
        t = k * DT
        plant.step(u, DT, d=src.d(t))
        snap = ctrl.get_state()
        u_read = ctrl.control_measured(t + DT, eta, r)
        ctrl.set_state(snap)
        eta, r = plant.outputs(M)["eta"], src.r(t + DT)
        ctrl.control_measured(t + DT, eta, r)
        u = u_read
        o = plant.outputs(M)
        rows.append([o["y"][0], o["y"][1], r[0], r[1], u[0], u[1], o["w"][0]])
    return np.array(rows)


def test_libcosim_runs_the_three_component_ssp():
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except Exception as exc:     # pragma: no cover
        pytest.skip(f"libcosimpy not installable here: {exc}")
    log_output_level(CosimLogLevel.WARNING)
    from sbcontrol.cosim import write_ssp
    ex = example(NAME)
    paths = built(NAME, M)
    work = tmpdir()
    t_end = 0.2
    path = write_ssp(ex, work / "regulation.ssp", M=M, fmu_dir=fmu_dir(NAME, M), t_end=t_end)
    with zipfile.ZipFile(path) as z:
        z.extractall(work / "ssp")
        ssd = z.read("SystemStructure.ssd").decode()
    for conn in ('startElement="signals" startConnector="d" endElement="plant"',
                 'startElement="signals" startConnector="r[1]" endElement="controller"',
                 'startElement="plant" startConnector="eta[2]" endElement="controller"',
                 'startElement="controller" startConnector="u[1]" endElement="plant"'):
        assert conn in ssd, conn
    execution = CosimExecution.from_ssp_file(ssp_path=str(work / "ssp"),
                                             step_size=int(round(DT * 1e9)))
    infos = {s.name.decode(): s.index for s in execution.slave_infos()}
    assert set(infos) == {"plant", "controller", "signals"}
    mds = _mds()
    vr = {r: {v.name: v.valueReference for v in md.modelVariables} for r, md in mds.items()}
    obs = CosimObserver.create_last_value()
    assert execution.add_observer(observer=obs)
    names = [("plant", "y[1]"), ("plant", "y[2]"), ("signals", "r[1]"), ("signals", "r[2]"),
             ("controller", "u[1]"), ("controller", "u[2]"), ("plant", "w[1]")]
    K = int(round(t_end / DT))
    got = []
    for _ in range(K):
        assert execution.step()
        got.append([obs.last_real_values(slave_index=infos[r], variable_references=[vr[r][n]])[0]
                    for r, n in names])
    got = np.array(got)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, _jacobi_emulation(K), rtol=0, atol=1e-9)
    assert set(paths) == set(infos)


def test_fmi3_fmus_close_the_same_loop():
    """FMI 3.0 co-simulation FMUs (array variables) of the three roles, Gauss-Seidel by
    hand: the in-process numbers (u, y, w) within 1e-9."""
    from fmu_support import Instance3, built3
    from sbcontrol_core.loop import run_closed_loop
    paths = built3(NAME, M)
    assert set(paths) == {"plant_cs", "controller_cs", "signals_cs"}
    K = 40
    ref = run_closed_loop(example(NAME), t_end=K * DT, dt=DT, M=M)
    p, c, s = (Instance3(paths[k], k) for k in ("plant_cs", "controller_cs", "signals_cs"))
    try:
        assert [v.name for v in c.md.modelVariables if v.causality == "input"] == ["eta", "r"]
        rows = []
        for k in range(K + 1):
            t = k * DT
            r, d = s.get("r"), s.get("d")
            c.set("eta", p.get("eta"))
            c.set("r", r)
            u = c.get("u")
            rows.append(np.concatenate([u, p.get("y"), p.get("w")]))
            if k < K:
                p.set("u", u)
                p.set("d", d)
                for inst in (s, p, c):
                    inst.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=DT)
    finally:
        for inst in (p, c, s):
            inst.close()
    got = np.array(rows)
    want = np.column_stack([ref.u, ref.diagnostics["y[1]"], ref.diagnostics["y[2]"], ref.w])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_plant_step_with_d_from_outside():
    """step(u, dt, d=...) holds d over the step: bit for bit the plant whose own d(t) is
    that constant; a bad d is rejected with the state unchanged."""
    from sbcontrol_core.base import SbcontrolError
    from sbcontrol_core.examples import automatica2023_regulation as R
    from sbcontrol_core.examples import resolve_parameters
    params = resolve_parameters(example(NAME))
    own = R.make_plant(params)                 # d(t) = v3 = 1/4 from its SignalSource
    fed = R.make_plant(params)
    u = np.array([0.1, -0.2])
    for _ in range(20):
        own.step(u, DT)
        fed.step(u, DT, d=np.array([0.25]))
    assert np.array_equal(own.X, fed.X) and np.array_equal(own.w, fed.w)
    other = R.make_plant(params)
    for _ in range(20):
        other.step(u, DT, d=np.array([-0.2]))
    assert np.abs(other.w - own.w).max() > 1e-3
    before = fed.get_state()
    for bad in (np.array([np.nan]), np.array([0.1, 0.2])):
        with pytest.raises(SbcontrolError):
            fed.step(u, DT, d=bad)
        assert np.array_equal(fed.X, before["X"]) and fed.t == before["t"]
