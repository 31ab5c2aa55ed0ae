"""The native FMI 2 binary's direct paths over the binding's shared buffers (issue 20).

The binary copies a Real get with nothing to evaluate, a Real set of finite inputs, the
input / output derivatives of the derivative group and a sampled FMU's doStep with
nothing to evaluate itself, without calling the slave (fmus/native/sbc_native.h
SbcShared).  Checked here: the closed loop through the FMUs gives the in-process
numbers bit for bit (csl2024, rd-dirichlet's best row with the input polynomial); the
direct paths really skip the slave, and give what the slave gives; everything else
(a non-finite value, an order out of range, a new step size, an evaluation to do)
still reaches the slave, with its statuses and messages; fmi2Reset hands over new
buffers.
"""
from __future__ import annotations

import ctypes as C
import gc

import numpy as np
import pytest

from fmu_support import REAL, built, build_kwargs, example, fmu_dir, has_example

pytestmark = pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet")

OK, WARNING, DISCARD, ERROR = range(4)
RD_ROW = {"N_plant": 24, "hold_order": 3, "n_fit": 12}      # the README's best row


def _runs(name, M, **kw):
    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.loop import run_closed_loop
    ex = example(name)
    built(name, M)
    ref = run_closed_loop(ex, M=M, **kw)
    return ref, [run_fmu_closed_loop(ex, M=M, fmu_dir=fmu_dir(name, M), fast=fast,
                                     **build_kwargs(name), **kw) for fast in (True, False)]


@pytest.mark.parametrize("name, kw", [
    (REAL, {"t_end": 0.3}),
    ("rd-dirichlet", {"t_end": 1.0, "dt": 0.02, "params": RD_ROW})], ids=["csl2024", "rd-best"])
def test_fmu_loop_is_bit_for_bit_the_in_process_loop(name, kw):
    if not has_example(name):
        pytest.skip(f"{name} not written yet")
    ref, runs = _runs(name, 30, **kw)
    for res in runs:                  # the fast path (direct copies) and fmpy's lists
        assert np.array_equal(res.u, ref.u)          # max |u_fmu - u_in| = 0
        assert np.array_equal(res.x, ref.x) and np.array_equal(res.w, ref.w)
        ca, cb = ref.columns(), res.columns()
        assert list(ca) == list(cb)
        assert all(np.array_equal(ca[k], cb[k]) for k in ca)


# ------------------------------------------------------------ the direct paths
def _open(name, role):
    from sbcontrol.cosim import FmuInstance, parameter_assignments
    from sbcontrol_core.examples import resolve_parameters
    ex = example(name)
    params = RD_ROW if name == "rd-dirichlet" else None
    values = resolve_parameters(ex, params)
    if name == "rd-dirichlet":
        values["hold_dt"] = 0.02
    inst = FmuInstance(built(name, 30)[role], role)
    inst.initialize(parameter_assignments(ex, values, role))
    return inst


def _slave(inst, but=None):
    """The Python slave object behind an FmuInstance (same interpreter: fmpy host), other
    than ``but``."""
    from fmus.adapter import CoSimulation2
    found = [o for o in gc.get_objects() if issubclass(type(o), CoSimulation2)  # no proxies
             and o.instance_name == inst._instance_name and o is not but]
    assert len(found) == 1
    return found[0]


def _count(monkeypatch, obj, name):
    """Count the calls of the method ``name`` of the slave's class."""
    calls = []
    cls, orig = type(obj), getattr(type(obj), name)

    def counted(self, *args):
        calls.append(args)
        return orig(self, *args)
    monkeypatch.setattr(cls, name, counted)
    return calls


def _real(inst, fname, names, values=None):
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference
    n = len(names)
    vr = (fmi2ValueReference * n)(*inst.vrs(names))
    buf = (fmi2Real * n)(*(values if values is not None else [0.0] * n))
    st = inst.bare(fname)(inst.handle(), vr, C.c_size_t(n), buf)
    return st, list(buf)


def _derivatives(inst, fname, names, orders, values=None):
    from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference
    n = len(names)
    vr = (fmi2ValueReference * n)(*inst.vrs(names))
    order = (fmi2Integer * n)(*orders)
    buf = (fmi2Real * n)(*(values if values is not None else [0.0] * n))
    return inst.bare(fname)(inst.handle(), vr, C.c_size_t(n), order, buf), list(buf)


@pytest.fixture
def pair():
    p, c = _open(REAL, "plant"), _open(REAL, "controller")
    yield p, c, _slave(p), _slave(c)
    p.close()
    c.close()


def test_finite_inputs_and_clean_reads_skip_the_slave(pair, monkeypatch):
    p, c, ps, cs = pair
    sets, gets = _count(monkeypatch, cs, "fmi2_set_real_from"), \
        _count(monkeypatch, cs, "fmi2_get_real_into")
    refresh = _count(monkeypatch, cs, "_sbc_refresh")
    outs = [v.name for v in p.md.modelVariables if v.causality == "output"]
    ins = [v.name for v in c.md.modelVariables if v.causality == "input"]
    st, y = _real(p, "fmi2GetReal", outs)
    assert st == OK and np.array_equal(y, _slave(p).b.values[p.vrs(outs)])
    vals = [y[outs.index(n)] for n in ins]
    assert _real(c, "fmi2SetReal", ins, vals)[0] == OK
    assert np.array_equal(cs.b.values[c.vrs(ins)], vals) and cs.b.dirty
    st, u = _real(c, "fmi2GetReal", ["u"])           # the slave evaluates (refresh) ...
    assert st == OK and len(refresh) == 1 and not cs.b.dirty
    expect = cs.b.role.evaluate(cs.b.core, cs.b.t, cs.b._inputs(), cs.b.params)["u"]
    assert np.array_equal(u, expect)
    assert _real(c, "fmi2GetReal", ["u"]) == (OK, u)  # ... once
    assert len(refresh) == 1
    assert _real(c, "fmi2GetReal", ins)[1] == vals    # inputs: nothing to evaluate
    assert sets == [] and gets == []


def test_a_non_finite_input_reaches_the_slave(pair, monkeypatch):
    p, c, ps, cs = pair
    sets = _count(monkeypatch, ps, "fmi2_set_real_from")
    n = len(p.messages)
    assert _real(p, "fmi2SetReal", ["u"], [float("inf")])[0] == WARNING
    assert len(sets) == 1 and any("non-finite value set" in m for _, _, m in p.messages[n:])
    assert p.raw("fmi2DoStep")(p.fmu.component, 0.0, 1e-3, 1) == DISCARD
    assert _real(p, "fmi2SetReal", ["u"], [0.25])[0] == OK and len(sets) == 1
    assert p.raw("fmi2DoStep")(p.fmu.component, 0.0, 1e-3, 1) == OK


def test_a_sampled_step_with_nothing_to_evaluate_skips_the_slave(pair, monkeypatch):
    p, c, ps, cs = pair
    steps = _count(monkeypatch, cs, "do_step")
    do = c.raw("fmi2DoStep")
    assert do(c.fmu.component, 0.0, 1e-3, 1) == OK      # new step size: the slave checks it
    assert len(steps) == 1 and cs.b.t == 1e-3
    _real(c, "fmi2GetReal", ["u"])                     # evaluated at the FMU's time
    for k in range(1, 4):                               # the binary advances the clock
        assert do(c.fmu.component, k * 1e-3, 1e-3, 1) == OK
    assert len(steps) == 1 and cs.b.t == 4e-3 and cs.b.dirty == cs.b.role.resample
    assert do(c.fmu.component, 4e-3, 2e-3, 1) == OK     # another step size: the slave again
    assert len(steps) == 2 and cs.b.t == 6e-3
    ins = [v.name for v in c.md.modelVariables if v.causality == "input"]
    _real(c, "fmi2SetReal", ins[:1], [0.5])             # inputs changed: the slave evaluates
    assert do(c.fmu.component, 6e-3, 2e-3, 1) == OK and len(steps) == 3
    _real(c, "fmi2SetReal", ins[:1], [float("nan")])    # the slave discards, the clock stays
    assert do(c.fmu.component, 8e-3, 2e-3, 1) == DISCARD and len(steps) == 4
    assert cs.b.t == 8e-3 and any("not finite" in m for _, _, m in c.messages)


def test_derivatives_in_the_shared_buffers():
    if not has_example("rd-dirichlet"):
        pytest.skip("rd-dirichlet not written yet")
    p, c = _open("rd-dirichlet", "plant"), _open("rd-dirichlet", "controller")
    try:
        ps, cs = _slave(p), _slave(c)
        outs = [v.name for v in p.md.modelVariables if v.causality == "output"]
        ins = [v.name for v in c.md.modelVariables if v.causality == "input"]
        _, y = _real(p, "fmi2GetReal", outs)
        _real(c, "fmi2SetReal", ins, [y[outs.index(n)] for n in ins])
        st, d = _derivatives(c, "fmi2GetRealOutputDerivatives", ["u"] * 3, [1, 2, 3])
        assert st == OK and np.array_equal(d, cs.b.derivatives[:3, 0]) and any(d)
        # set directly: the values and the degree of the polynomial
        assert _derivatives(p, "fmi2SetRealInputDerivatives", ["u"] * 3, [1, 2, 3],
                            [0.5, -2.0, 0.0])[0] == OK
        assert np.array_equal(ps.b.derivatives[:3, 0], [0.5, -2.0, 0.0])
        assert ps.b._degree == 2                       # the highest non-zero order
        assert _derivatives(p, "fmi2SetRealInputDerivatives", ["u"], [3], [1.0])[0] == OK
        assert ps.b._degree == 3
        assert _derivatives(p, "fmi2SetRealInputDerivatives", ["u"] * 2, [2, 3],
                            [0.0, 0.0])[0] == OK and ps.b._degree == 1
        # beyond the plant's orders, or not finite: the slave refuses and says why
        n = len(p.messages)
        assert _derivatives(p, "fmi2SetRealInputDerivatives", ["u"], [9], [1.0])[0] == ERROR
        assert any("orders" in m for _, _, m in p.messages[n:])
    finally:
        p.close()
        c.close()


def test_reset_hands_over_new_buffers(pair):
    p, c, ps, cs = pair
    assert _real(p, "fmi2SetReal", ["u"], [0.125])[0] == OK
    p.call("reset")
    p.initialize()
    fresh = _slave(p, but=ps)                # the one the binary made at fmi2Reset
    assert _real(p, "fmi2SetReal", ["u"], [0.375])[0] == OK
    assert fresh.b.values[p.vr["u"]] == 0.375 and ps.b.values[p.vr["u"]] == 0.125
    assert _real(p, "fmi2GetReal", ["u"]) == (OK, [0.375])
