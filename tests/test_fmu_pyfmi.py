"""pyfmi (Modelon's FMI host on FMI Library) drives every FMU of every example.

Issue 8 asks "pyfmi's check passes".  pyfmi has no wheel for this Python on PyPI,
so these tests run only where pyfmi imports (CI usually skips them); docs/pyfmi.md
gives the commands that build it (FMIL 3.0.4, Assimulo 3.8.0, PyFMI 2.21.0 from source).

For every FMI 2.0 co-simulation FMU (plants, controllers, signal sources):
``load_fmu`` (log level 7), ``simulate()`` with pyfmi's default CS algorithm over the
default experiment, manual ``do_step`` reproducing it, FMU state get/set/serialize/
deserialize (bit-identical replay, also in a second instance), crafted/truncated state
bytes, reset, and careless use (out-of-range or NaN parameters, NaN inputs, a wrong
communication point, a huge step, stepping or setting after terminate): the status
pyfmi sees and the reason our FMU logs.

Across hosts: pyfmi's simulate of the csl2024 plant equals fmpy's simulate_fmu of the
same FMU; a Gauss-Seidel loop written with pyfmi's calls equals ``sbcontrol run
csl2024 --fmu``; pyfmi's ``Master`` (a Jacobi master: the plant integrates with the
controller output of the previous exchange) equals an fmpy replay of that scheme, and
its distance to the Gauss-Seidel loop halves with the step (first order, a property
of the master algorithm, not of the FMUs).

FMI 3.0: pyfmi 2.21 imports only Model Exchange FMUs (our FMI 3 CS FMUs are refused
with "not yet supported"); it sizes the continuous-state vector from the number of
<ContinuousStateDerivative> elements (FMIL's XML count before instantiation), so our
ME plants declare one scalar state ``s_i`` per entry (an array state ``s`` of 41 values
was 1 state to pyfmi and never simulated); every ME plant simulates in pyfmi and equals
fmpy's CVode run to the solver tolerance.  pyfmi 2.21 reads an FMI 3 array variable as
one value (our FMU refuses nValues = 1 for an array of 2), so its result filter holds
the scalar variables only.
pyfmi's ``__dealloc__`` after an explicit ``free_instance()`` calls terminate/free again
with a NULL instance: our native binaries return an error, pythonfmu3's stock FMI 3
binary segfaults (xfail where an FMU keeps it); FMI 3 runs go to subprocesses for that
reason.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pyfmi = pytest.importorskip("pyfmi")

from fmu_support import REAL, built, built3, example, has_example, tmpdir  # noqa: E402

from pyfmi.fmi import FMUException  # noqa: E402

pytestmark = pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet")

M = 30
OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
LAST_SUCCESSFUL_TIME, TERMINATED = 2, 3          # fmi2StatusKind
PARAMETER, INPUT, OUTPUT = 0, 2, 3               # pyfmi's FMI 2 causality codes
INTEGER = 1                                      # pyfmi's FMI 2 type code
LOGDIR = tmpdir()          # pyfmi writes logs/results to the cwd unless told; removed at exit


def _names():
    from sbcontrol_core.examples import example_names
    return example_names()


def _roles(name):
    ex = example(name)
    return [r.name for r in ex.fmu_roles] if ex.fmu_roles else ["plant", "controller"]


CASES = [(n, r) for n in _names() for r in _roles(n)]


def load(path, tag=""):
    """pyfmi model with the full log (level 7) in a file of our own (not the cwd)."""
    log = LOGDIR / f"{Path(path).stem}{tag}_{os.getpid()}.txt"
    return pyfmi.load_fmu(str(path), log_level=7, log_file_name=str(log))


def fmu_messages(model):
    """The FMU's own log messages as pyfmi recorded them (FMIL module 'Model')."""
    return [line.split(": ", 1)[1] for line in model.get_log() if "module = Model" in line]


class Watch:
    """The FMU messages logged since construction."""

    def __init__(self, model):
        self.model, self.n = model, len(fmu_messages(model))

    def new(self):
        return fmu_messages(self.model)[self.n:]

    def text(self):
        return " | ".join(self.new())


def sim_options(model, ncp=500):
    opts = model.simulate_options()
    opts["result_handling"] = "memory"
    opts["ncp"] = ncp
    return opts


def start(model):
    model.reset()
    model.setup_experiment(start_time=0.0)
    model.initialize()


class Fmu:
    """One loaded FMU with its variable lists (module-scoped, shared by the checks)."""

    def __init__(self, name, role):
        self.name, self.role = name, role
        self.path = built(name, M)[role]
        self.m = load(self.path)
        variables = self.m.get_model_variables()
        self.outputs = [n for n, v in variables.items() if v.causality == OUTPUT]
        self.inputs = [n for n, v in variables.items() if v.causality == INPUT]
        self.parameters = [n for n, v in variables.items() if v.causality == PARAMETER]
        self.types = {n: v.type for n, v in variables.items()}
        self.out_vr = np.array([self.m.get_variable_valueref(n) for n in self.outputs],
                               dtype=np.uint32)
        t0 = self.m.get_default_experiment_start_time()
        t1 = self.m.get_default_experiment_stop_time()
        self.h = (t1 - t0) / 500                  # pyfmi's CS step: (stop - start) / ncp
        self._sim = None

    def out(self):
        return np.array(self.m.get_real(self.out_vr))

    def simulated(self):
        """pyfmi's default CS simulate (ncp = 500) of a reset instance, memoized."""
        if self._sim is None:
            self.m.reset()
            res = self.m.simulate(options=sim_options(self.m))
            self._sim = {"time": np.array(res["time"]),
                         **{n: np.array(res[n], dtype=float) for n in self.outputs}}
        return self._sim


@pytest.fixture(scope="module", params=CASES, ids=[f"{n}-{r}" for n, r in CASES])
def fmu(request):
    f = Fmu(*request.param)
    yield f
    f.m.free_instance()


# ---------------------------------------------------------------------------- per FMU
def test_load(fmu):
    m = fmu.m
    assert type(m).__name__ == "FMUModelCS2"
    caps = m.get_capability_flags()
    assert caps["needsExecutionTool"] is False            # pyfmi refuses "true"
    assert caps["canGetAndSetFMUstate"] and caps["canSerializeFMUstate"]
    assert fmu.outputs
    assert bool(fmu.inputs) == (fmu.role != "signals")
    ranged = [p for p in fmu.parameters
              if max(abs(m.get_variable_min(p)), abs(m.get_variable_max(p))) < 1e300]
    lower = {p: m.get_variable_min(p) for p in ranged}
    assert all(lower[p] <= m.get_variable_start(p) <= m.get_variable_max(p) for p in ranged)


def test_simulate_default_experiment(fmu):
    sim = fmu.simulated()
    t1 = fmu.m.get_default_experiment_stop_time()
    assert sim["time"].size == 501 and sim["time"][-1] == pytest.approx(t1)
    for n in fmu.outputs:
        assert np.all(np.isfinite(sim[n])), n
    if fmu.role == "plant":     # the state moves (u held at its start value)
        assert any(np.ptp(sim[n]) > 0 for n in fmu.outputs)


def test_manual_do_step_reproduces_simulate(fmu):
    sim = fmu.simulated()
    start(fmu.m)
    t = 0.0
    for k in range(1, 6):
        assert fmu.m.do_step(t, fmu.h) == OK
        t += fmu.h
        assert np.array_equal(fmu.out(), [sim[n][k] for n in fmu.outputs]), k


def test_fmu_state_replay_and_serialization(fmu):
    m, h = fmu.m, fmu.h
    start(m)
    for k in range(3):
        assert m.do_step(k * h, h) == OK
    t = 3 * h
    state = m.get_fmu_state()
    assert [m.do_step(t + k * h, h) for k in range(3)] == [OK] * 3
    ahead = fmu.out()
    m.set_fmu_state(state)
    assert [m.do_step(t + k * h, h) for k in range(3)] == [OK] * 3
    assert np.array_equal(fmu.out(), ahead)
    blob = m.serialize_fmu_state(state)
    restored = m.deserialize_fmu_state(blob)
    m.set_fmu_state(restored)
    assert [m.do_step(t + k * h, h) for k in range(3)] == [OK] * 3
    assert np.array_equal(fmu.out(), ahead)
    m.free_fmu_state(state)
    m.free_fmu_state(restored)
    # the same bytes in a second instance of the FMU
    other = load(fmu.path, "_second")
    try:
        start(other)
        other.set_fmu_state(other.deserialize_fmu_state(blob))
        assert [other.do_step(t + k * h, h) for k in range(3)] == [OK] * 3
        assert np.array_equal(other.get_real(fmu.out_vr), ahead)
    finally:
        other.free_instance()


def test_crafted_and_truncated_state_bytes_rejected(fmu):
    m, h = fmu.m, fmu.h
    start(m)
    assert m.do_step(0.0, h) == OK
    state = m.get_fmu_state()
    blob = m.serialize_fmu_state(state)
    m.free_fmu_state(state)
    before = fmu.out()
    crafted = blob[0].copy()
    crafted[8:40] = 7
    truncated = blob[0][:blob[0].size // 2].copy()
    for data, reason in [(crafted, "rejected"), (truncated, "truncated")]:
        w = Watch(m)
        with pytest.raises(FMUException, match="deserializing"):
            m.deserialize_fmu_state([data, blob[1]])
        assert "fmi2DeSerializeFMUstate" in w.text() and reason in w.text(), w.text()
        assert np.array_equal(fmu.out(), before)
    # fmi2Error puts the instance in the error state (FMI 2.0 5.2.2): reset recovers
    w = Watch(m)
    assert m.do_step(h, h) == ERROR and "error state" in w.text()
    start(m)
    assert m.do_step(0.0, h) == OK


def test_reset_reproduces_simulate(fmu):
    first = fmu.simulated()
    fmu.m.reset()
    again = fmu.m.simulate(options=sim_options(fmu.m))
    for n in fmu.outputs:
        assert np.array_equal(np.array(again[n], dtype=float), first[n]), n


def _bad_value(m, name, typ):
    hi = m.get_variable_max(name)
    if hi < 1e300:
        return (int(hi) * 10 + 1 if typ == INTEGER else 10.0 * hi + 1.0), "outside"
    return (None if typ == INTEGER else float("nan")), "not finite"


def test_bad_parameters_rejected_unchanged(fmu):
    m = fmu.m
    tried = 0
    for p in fmu.parameters:
        value, reason = _bad_value(m, p, fmu.types[p])
        if value is None:
            continue
        m.reset()
        old = m.get_variable_start(p)       # fmi2GetReal is not allowed before initialization
        w = Watch(m)
        with pytest.raises(FMUException, match="Failed to set"):
            m.set(p, value)
        assert reason in w.text() and p in w.text(), w.text()
        # fmi2Error -> error state until reset; then the default value is in force
        with pytest.raises(FMUException):
            m.setup_experiment(start_time=0.0)
        start(m)
        assert m.get(p)[0] == old and m.do_step(0.0, fmu.h) == OK
        tried += 1
    assert tried == len(fmu.parameters) - sum(
        1 for p in fmu.parameters if _bad_value(m, p, fmu.types[p])[0] is None)


def test_nan_input_discards_then_recovers(fmu):
    if not fmu.inputs:
        pytest.skip("no inputs")
    m, h, name = fmu.m, fmu.h, fmu.inputs[0]
    start(m)
    good = m.get(name)
    w = Watch(m)
    # our setReal returns fmi2Warning; pyfmi raises on any status other than fmi2OK
    with pytest.raises(FMUException, match="Failed to set"):
        m.set(name, float("nan"))
    assert "non-finite" in w.text(), w.text()
    w = Watch(m)
    assert m.do_step(0.0, h) == DISCARD
    assert "not finite" in w.text(), w.text()
    assert m.get_real_status(LAST_SUCCESSFUL_TIME) == 0.0
    assert not m.get_boolean_status(TERMINATED)
    m.set(name, good)
    assert m.do_step(0.0, h) == OK


def test_state_machine(fmu):
    m, h = fmu.m, fmu.h
    start(m)
    w = Watch(m)
    assert m.do_step(-1.0, h) == ERROR                     # not the FMU's time
    assert "differs from the FMU's time" in w.text(), w.text()
    start(m)
    assert m.do_step(0.0, h) == OK
    m.terminate()
    w = Watch(m)
    assert m.do_step(h, h) == ERROR
    assert "not allowed in state terminated" in w.text(), w.text()
    start(m)
    m.terminate()
    w = Watch(m)
    with pytest.raises(FMUException):
        m.set((fmu.inputs or fmu.parameters)[0], 1.0)
    assert "not allowed in state terminated" in w.text(), w.text()
    start(m)
    assert m.do_step(0.0, h) == OK


def test_huge_step_refused_or_done(fmu):
    m, h = fmu.m, fmu.h
    start(m)
    w = Watch(m)
    status = m.do_step(0.0, 1e5)
    if fmu.role == "plant":
        assert status == DISCARD, w.text()
        assert m.get_real_status(LAST_SUCCESSFUL_TIME) == 0.0
        assert not m.get_boolean_status(TERMINATED)
        assert m.do_step(0.0, h) == OK                     # still usable
    else:                       # sampled FMUs: no work grows with the step
        assert status == OK, w.text()


# ---------------------------------------------------------------------- across hosts
def _pair():
    paths = built(REAL, M)
    return load(paths["plant"], "_pair"), load(paths["controller"], "_pair")


def test_csl2024_plant_pyfmi_equals_fmpy():
    """Same (t_k, h) sequence -> identical numbers.  fmpy's simulate_fmu steps with
    (k+1) h - k h (step sizes that differ in the last bits), pyfmi with one h; the
    open-loop plant (u held at -6.02) blows up, |w| ~ 1e22 at t = 5 s, where
    w1' = w1 sin(2 w1) + w2 amplifies any last-bit difference: compare on t <= 1 s."""
    from fmpy import simulate_fmu
    from sbcontrol.cosim import FmuInstance
    path = built(REAL, M)["plant"]
    m = load(path, "_vs_fmpy")
    try:
        outs = list(m.get_model_variables(causality=OUTPUT).keys())
        for ncp in (500, 5000):                   # h = 10 ms, 1 ms (the default step)
            m.reset()
            res = m.simulate(options=sim_options(m, ncp))
            mine = np.column_stack([np.array(res[n], dtype=float) for n in outs])
            h = 5.0 / ncp
            # (a) fmpy's FMU2Slave on pyfmi's grid (t_k = linspace, h fixed)
            inst = FmuInstance(path, "same_grid")
            try:
                inst.initialize()
                get, step = inst.fast_getter(outs), inst.raw("fmi2DoStep")
                rows = [get().copy()]
                for tk in np.linspace(0.0, 5.0, ncp + 1)[:-1]:
                    assert step(inst.fmu.component, tk, h, 1) == OK
                    rows.append(get().copy())
            finally:
                inst.close()
            assert np.array_equal(mine, np.array(rows)), ncp
            # (b) fmpy's own simulate_fmu
            ref = simulate_fmu(str(path), stop_time=5.0, step_size=h, output_interval=h,
                               output=outs)
            theirs = np.column_stack([np.array(ref[n], dtype=float) for n in outs])
            t = np.array(ref["time"], dtype=float)
            assert np.unique(np.diff(t)).size > 1          # fmpy's steps vary in the last bits
            early = t <= 1.0
            rel = np.max(np.abs(mine[early] - theirs[early])) / np.max(np.abs(theirs[early]))
            assert rel <= 1e-9, (ncp, rel)                  # measured 7.6e-13 / 5.6e-12
    finally:
        m.free_instance()


def _gauss_seidel_pyfmi(plant, ctrl, dt, K):
    """The master of sbcontrol.cosim.FmuIO written with pyfmi's calls."""
    p_out = list(plant.get_model_variables(causality=OUTPUT).keys())
    c_in = list(ctrl.get_model_variables(causality=INPUT).keys())
    u_names = list(ctrl.get_model_variables(causality=OUTPUT).keys())
    vr = lambda m, names: np.array([m.get_variable_valueref(n) for n in names],  # noqa: E731
                                   dtype=np.uint32)
    p_vr, c_vr, u_vr, pu_vr = vr(plant, p_out), vr(ctrl, c_in), vr(ctrl, u_names), \
        vr(plant, u_names)
    for m in (plant, ctrl):
        start(m)
    rows_u, rows_out = [], []
    for k in range(K + 1):
        y = np.array(plant.get_real(p_vr))
        ctrl.set_real(c_vr, y[:len(c_in)])
        u = np.array(ctrl.get_real(u_vr))
        rows_u.append(u)
        rows_out.append(y)
        if k < K:
            plant.set_real(pu_vr, u)
            assert plant.do_step(k * dt, dt) == OK and ctrl.do_step(k * dt, dt) == OK
    return p_out, np.array(rows_u), np.array(rows_out)


def _reference_run(dt, name=REAL, t_end=5.0):
    from sbcontrol.cosim import run_fmu_closed_loop
    from fmu_support import fmu_dir
    built(name, M)
    return run_fmu_closed_loop(example(name), t_end=t_end, dt=dt, M=M,
                               fmu_dir=fmu_dir(name, M))


def test_gauss_seidel_loop_in_pyfmi_equals_sbcontrol_run():
    ref = _reference_run(0.001)
    plant, ctrl = _pair()
    try:
        names, u, out = _gauss_seidel_pyfmi(plant, ctrl, 0.001, 5000)
    finally:
        plant.free_instance()
        ctrl.free_instance()
    assert np.array_equal(u[:, 0], ref.u.reshape(len(ref.u), -1)[:, 0])
    w = out[:, [k for k, n in enumerate(names) if n.startswith("w[")]]
    assert np.array_equal(w, ref.w)
    assert np.array_equal(out[:, names.index("x_inf")], ref.x_inf)


def _master(dt):
    plant, ctrl = _pair()
    c_in = list(ctrl.get_model_variables(causality=INPUT).keys())
    conn = [(plant, n, ctrl, n) for n in c_in] + [(ctrl, "u", plant, "u")]
    master = pyfmi.Master([plant, ctrl], conn)
    opts = master.simulate_options()
    opts["step_size"] = dt
    opts["result_handling"] = "memory"
    res = master.simulate(0.0, 5.0, options=opts)
    out = {"time": np.array(res[plant]["time"]), "u": np.array(res[ctrl]["u"]),
           "w": np.column_stack([res[plant]["w[1]"], res[plant]["w[2]"]]),
           "x_inf": np.array(res[plant]["x_inf"])}
    plant.free_instance()
    ctrl.free_instance()
    return out


def _jacobi_fmpy(dt, K):
    """pyfmi's Master (master.pyx jacobi_algorithm) replayed through fmpy: step every
    FMU, read all connected outputs, then set all inputs; the result row is read after
    the exchange.  The controller's u depends on its inputs without delay, so pyfmi's
    check_algebraic_loops reports a loop and initialize() solves it (scipy root): the
    plant starts with u of the plant's initial outputs, not u of the controller's input
    start values (rounded to 8 digits in the modelDescription: x differs by 4e-9, u by
    3.5e-10); the initial exchange here does the same."""
    from sbcontrol.cosim import FmuInstance
    paths = built(REAL, M)
    plant, ctrl = FmuInstance(paths["plant"], "plant"), FmuInstance(paths["controller"], "ctrl")
    try:
        for i in (plant, ctrl):
            i.initialize()
        p_out = [v.name for v in plant.md.modelVariables if v.causality == "output"]
        c_in = [v.name for v in ctrl.md.modelVariables if v.causality == "input"]
        get_p, get_u = plant.fast_getter(p_out), ctrl.fast_getter(["u"])
        set_c, set_u = ctrl.fast_setter(c_in), plant.fast_setter(["u"])
        w_idx = [k for k, n in enumerate(p_out) if n.startswith("w[")]
        xi = p_out.index("x_inf")
        rows = {"u": [], "w": [], "x_inf": []}

        def exchange(initial=False):
            y, u = get_p().copy(), get_u().copy()
            set_c(y[:len(c_in)])
            if initial:         # the "algebraic loop" solved: u of the plant's outputs
                u = get_u().copy()
            set_u(u)
            rows["u"].append(get_u()[0])
            rows["w"].append(y[w_idx])
            rows["x_inf"].append(y[xi])
        exchange(initial=True)
        for k in range(K):
            assert plant.raw("fmi2DoStep")(plant.fmu.component, k * dt, dt, 1) == OK
            assert ctrl.raw("fmi2DoStep")(ctrl.fmu.component, k * dt, dt, 1) == OK
            exchange()
    finally:
        plant.close()
        ctrl.close()
    return {k: np.array(v) for k, v in rows.items()}


def test_pyfmi_master_is_jacobi_and_first_order_close_to_gauss_seidel():
    dist = {}
    for dt in (0.001, 0.0005):
        K = int(round(5.0 / dt))
        mas = _master(dt)
        assert mas["time"].size == K + 1
        jac = _jacobi_fmpy(dt, K)
        for key in ("u", "w", "x_inf"):
            assert np.array_equal(mas[key], jac[key]), (dt, key)    # measured: identical
        ref = _reference_run(dt)
        dist[dt] = np.max(np.abs(mas["w"] - ref.w))
    # measured: 4.14e-3 at 1 ms, 2.07e-3 at 0.5 ms
    assert 1.6 < dist[0.001] / dist[0.0005] < 2.5, dist


# ------------------------------------------------------------------------------ FMI 3
def _fmi3(name):
    return built3(REAL, M)[name]


def test_fmi3_cs_refused_by_pyfmi():
    from pyfmi.fmi import InvalidFMUException
    with pytest.raises(InvalidFMUException, match="not yet supported"):
        load(_fmi3("plant_cs"), "_cs3")


def test_fmi3_me_event_iteration_terminates():
    """pyfmi's event_update starts newDiscreteStatesNeeded at true and loops until the
    FMU writes false (issue 8: pythonfmu3's stock flags hung such masters); run in a
    subprocess with a timeout so that a hang fails instead of blocking the session.
    initialize() leaves an ME FMU in Event Mode (fmi3ExitInitializationMode), where FMI 3.0
    allows the event update but not fmi3EnterEventMode (the native binary refuses it)."""
    import subprocess
    import sys
    code = ("import pyfmi, sys; m = pyfmi.load_fmu(sys.argv[1], log_level=3, "
            "log_file_name=sys.argv[2]); m.initialize(); "
            "m.event_update(); print('flag', m.get_event_info().newDiscreteStatesNeeded)")
    out = subprocess.run([sys.executable, "-c", code, str(_fmi3("plant_me")),
                          str(LOGDIR / "me3_event.txt")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "flag False" in out.stdout


_ME3_SIMULATE = """
import json, sys
import numpy as np
import pyfmi
path, log, result, t_end, ncp = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
m = pyfmi.load_fmu(path, log_level=7, log_file_name=log)
n_states, _ = m.get_ode_sizes()
scalars = json.loads(sys.argv[6])     # the scalar outputs
names = [n for n in m.get_model_variables() if n.startswith("s_") or n in scalars]
opts = m.simulate_options()
opts["solver"] = "Radau5ODE"          # our Assimulo is built without SUNDIALS (no CVode)
opts["Radau5ODE_options"]["rtol"] = 1e-10
opts["Radau5ODE_options"]["atol"] = 1e-12
opts["ncp"] = ncp
opts["filter"] = names                # pyfmi 2.21 reads FMI 3 arrays as one value each
opts["result_file_name"] = result
res = m.simulate(final_time=t_end, options=opts)
errors = [l for l in m.get_log() if "module = Model" in l and "Error" in l]
print(json.dumps({"n_states": int(n_states), "errors": errors[:2], "n_errors": len(errors),
                  "time": list(map(float, res["time"])),
                  "values": {n: list(map(float, res[n])) for n in names}}))
"""


def _me3_plants():
    return [n for n in _names() if any(example(n).role(r).stepped for r in _roles(n))]


@pytest.mark.parametrize("name", _me3_plants())
def test_fmi3_me_plant_simulates_in_pyfmi_as_in_fmpy(name):
    """pyfmi's FMI 3 ME simulate (Assimulo Radau5, rtol 1e-10) of the ME plant, inputs at
    their start values, 0.1 s, equals fmpy's simulate_fmu (CVode, rtol 1e-8, as in the
    host campaign of docs/native.md; tighter, its default mxstep gives up on the stiff
    plants) on every state s_i and scalar output at every 1 ms sample, to the solver
    tolerance (measured in docs/pyfmi.md).  pyfmi reads an FMI 3 array variable as one value (nValues = number of
    value references, FMI 3.0 wants the sum of the sizes; our FMU refuses that call), so
    the result filter holds the scalars only.  In a subprocess: see
    test_dealloc_after_free_instance."""
    import json
    import re
    import subprocess
    import sys
    from fmpy import read_model_description, simulate_fmu
    path = built3(name, M).get("plant_me")
    if path is None:
        pytest.skip(f"{name}: no model-exchange plant")
    md = read_model_description(str(path))
    scalars = [v.name for v in md.modelVariables
               if v.causality == "output" and not v.dimensions]
    t_end, ncp = 0.1, 100
    out = subprocess.run([sys.executable, "-c", _ME3_SIMULATE, str(path),
                          str(LOGDIR / f"me3_{name}.txt"), str(LOGDIR / f"me3_{name}.mat"),
                          str(t_end), str(ncp), json.dumps(scalars)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["n_errors"] == 0, got["errors"]
    states = [v.name for v in md.modelVariables if re.fullmatch(r"s_\d+", v.name)]
    assert got["n_states"] == len(md.derivatives) == len(states) > 0
    names = states + scalars
    assert sorted(got["values"]) == sorted(names)
    ref = simulate_fmu(str(path), stop_time=t_end, output_interval=t_end / ncp,
                       relative_tolerance=1e-8, output=names)
    t = np.array(got["time"])
    keep = [int(np.argmin(np.abs(t - tr))) for tr in ref["time"]]
    np.testing.assert_allclose(t[keep], ref["time"], rtol=0, atol=1e-12)
    mine = np.column_stack([np.array(got["values"][n])[keep] for n in names])
    theirs = np.column_stack([np.array(ref[n], dtype=float) for n in names])
    assert np.ptp(mine[:, :len(states)], axis=0).max() > 0          # the state moves
    scale = np.max(np.abs(theirs))
    dev = np.max(np.abs(mine - theirs))
    print(f"{name}: {len(states)} states, max |pyfmi - fmpy| {dev:.2g} "
          f"(relative {dev / scale:.2g}), max |value| {scale:.3g}")
    assert dev <= 1e-5 * scale, (dev, scale)


def _parameters_at(name, dt):
    """{role: [(name, value, is_integer)]}: the parameters ``sbcontrol run`` assigns at
    sample time dt (Sampling derives the internal steps from dt, e.g. the regulation
    example's plant_h, observer_dt, dtau; the FMUs' start values are those at the
    example's own dt)."""
    from sbcontrol.cosim import parameter_assignments
    from sbcontrol_core.examples import resolve_parameters
    from sbcontrol_core.loop import with_hold_span
    ex = example(name)
    values = with_hold_span(ex, resolve_parameters(ex), None, dt)
    return {role: parameter_assignments(ex, values, role) for role in ex.role_names}


def _master_wired(name, dt, t_end):
    """pyfmi.Master over all FMUs of ``name``, connected by name (sbcontrol.cosim.wiring),
    with the parameters sbcontrol run assigns at dt."""
    from fmpy import read_model_description
    from sbcontrol.cosim import wiring
    paths = built(name, M)
    models = {r: load(p, "_wired") for r, p in paths.items()}
    for role, assignments in _parameters_at(name, dt).items():
        for var, value, _ in assignments:
            models[role].set(var, value)
    conn = wiring({r: read_model_description(str(p)) for r, p in paths.items()})
    master = pyfmi.Master(list(models.values()),
                          [(models[src], out, models[role], inp)
                           for (role, inp), (src, out) in conn.items()])
    opts = master.simulate_options()
    opts["step_size"] = dt
    opts["result_handling"] = "memory"
    res = master.simulate(0.0, t_end, options=opts)[models["plant"]]
    names = [n for n in models["plant"].get_model_variables(causality=OUTPUT) if n.startswith("w[")]
    w = np.column_stack([np.array(res[n], dtype=float) for n in names])
    for m in models.values():
        m.free_instance()
    return w


def _jacobi_wired_fmpy(name, dt, K):
    """``_jacobi_fmpy`` for the FMUs of ``name`` wired by name: the plant's w rows.
    Unlike pyfmi's Master, this replay reads no controller or signal output after the
    exchange (the FMUs evaluate at doStep, at the same FMU time a read uses)."""
    from sbcontrol.cosim import FmuInstance, wiring
    params = _parameters_at(name, dt)
    inst = {r: FmuInstance(p, r) for r, p in built(name, M).items()}
    try:
        conn = wiring({r: i.md for r, i in inst.items()})
        outs = {r: [v.name for v in i.md.modelVariables if v.causality == "output"]
                for r, i in inst.items()}
        ins = {r: [n for (dst, n) in conn if dst == r] for r in inst}
        get = {r: inst[r].fast_getter(outs[r]) for r in inst}
        put = {r: inst[r].fast_setter(ins[r]) for r in inst if ins[r]}
        for r, i in inst.items():
            i.initialize(params[r])
        w_idx = [k for k, n in enumerate(outs["plant"]) if n.startswith("w[")]

        def exchange():
            y = {(r, n): v for r in inst for n, v in zip(outs[r], get[r]().copy())}
            for r in put:
                put[r](np.array([y[conn[(r, n)]] for n in ins[r]]))
        exchange()
        exchange()          # the loop pyfmi's initialize solves (plants: no feedthrough)
        rows = [get["plant"]()[w_idx].copy()]
        for k in range(K):
            for i in inst.values():
                assert i.raw("fmi2DoStep")(i.fmu.component, k * dt, dt, 1) == OK
            exchange()
            rows.append(get["plant"]()[w_idx].copy())
    finally:
        for i in inst.values():
            i.close()
    return np.array(rows)


@pytest.mark.skipif(not has_example("automatica2023-regulation"), reason="example missing")
def test_pyfmi_master_closes_three_fmu_regulation_loop():
    """plant, observer-based controller and signal source wired by name; pyfmi's Jacobi
    master vs the Gauss-Seidel loop of sbcontrol run, both with the internal steps of dt:
    the distance vanishes with dt (at least first order; measured 1.48e-4 at 2 ms,
    7.17e-5 at 1 ms on t <= 1 s; with the FMUs' default 2 ms internal steps at dt = 1 ms
    it was 1.22e-3, no convergence)."""
    name, t_end = "automatica2023-regulation", 1.0
    dist = {}
    for dt in (0.002, 0.001):
        w = _master_wired(name, dt, t_end)
        assert np.array_equal(w, _jacobi_wired_fmpy(name, dt, int(round(t_end / dt)))), dt
        ref = _reference_run(dt, name, t_end)
        assert w.shape == ref.w.shape and np.all(np.isfinite(w))
        dist[dt] = np.max(np.abs(w - ref.w))
    assert dist[0.002] / dist[0.001] > 1.6, dist


_FREE_THEN_DEALLOC = """
import gc, sys
import pyfmi
m = pyfmi.load_fmu(sys.argv[1], log_level=3, log_file_name=sys.argv[2])
m.initialize()
m.free_instance()
del m
gc.collect()
print("survived")
"""


@pytest.mark.parametrize("kind", ["fmi2", "fmi3_me"])
def test_dealloc_after_free_instance(kind):
    """pyfmi calls terminate and free again (on FMIL's NULL) when a model whose
    free_instance() was called is garbage-collected; the FMU must return an error, not
    crash the host (our native binaries return fmi2Error / fmi3Error for a NULL instance)."""
    import subprocess
    import sys

    from fmus.native import is_native
    path = built(REAL, M)["plant"] if kind == "fmi2" else _fmi3("plant_me")
    if not is_native(path):
        pytest.xfail("pythonfmu3's stock binary dereferences a NULL instance in fmi3Terminate "
                     "(SIGSEGV at address 0x38): pyfmi's free_instance() keeps "
                     "_initialized_fmu set, so its __dealloc__ calls fmi3Terminate / "
                     "fmi3FreeInstance again, with the NULL that FMIL stored after the first "
                     "free")
    out = subprocess.run([sys.executable, "-c", _FREE_THEN_DEALLOC, str(path),
                          str(LOGDIR / f"free_{kind}.txt")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "survived" in out.stdout, (out.returncode,
                                                             out.stderr[-1500:])
