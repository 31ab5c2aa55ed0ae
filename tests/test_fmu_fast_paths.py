"""The per-step fast paths of the FMU binding (issue 20) give what the general paths give.

Bindings are driven directly (no pythonfmu, no binary): references as the native binary
passes them (a memoryview over uint32 plus the host's bytes as the cache key) against
plain lists, consecutive (a slice) and scattered (indices), set and read back; a
non-finite input is still a Warning and the next doStep a Discard; the compiled
finiteness check equals numpy's on every layout.
"""
import numpy as np
import pytest

from fmus.binding import DISCARD, OK, WARNING, make_binding
from fmus.naming import layout_from_plant
from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.linalg import all_finite


@pytest.fixture(scope="module")
def bindings():
    ex = get_example("csl2024")
    values = resolve_parameters(ex)
    lay = layout_from_plant(ex.make_plant(values), 30, ex.make_controller(values, 30)).to_dict()
    logs = []
    out = {role: make_binding("csl2024", ex.module, role, 30, lay,
                              lambda m, s: logs.append((s, m))) for role in ("plant", "controller")}
    for b in out.values():
        b.setup_experiment(0.0)
        assert b.exit_initialization() == OK
    return out, logs


def _native(vrs):
    raw = np.asarray(vrs, dtype=np.uint32).tobytes()
    return memoryview(raw).cast("I"), raw


@pytest.mark.parametrize("pick", ["consecutive", "scattered", "one"])
def test_native_references_read_what_lists_read(bindings, pick):
    b = bindings[0]["plant"]
    outs = np.flatnonzero(b.is_output)
    vrs = {"consecutive": outs, "scattered": outs[::-1][::3], "one": outs[4:5]}[pick]
    by_list, st1 = b.get(list(map(int, vrs)))
    view, key = _native(vrs)
    by_view, st2 = b.get(view, True, key)
    assert st1 == st2 == OK
    np.testing.assert_array_equal(by_view, b.values[vrs])
    np.testing.assert_array_equal(by_list, b.values[vrs])
    assert (b.lookup(view, True, key)[5].__class__ is slice) == (pick != "scattered")


def test_native_set_of_inputs_and_a_non_finite_input(bindings):
    (bs, logs) = bindings
    c = bs["controller"]
    ins = np.flatnonzero(c.is_input)
    view, key = _native(ins)
    vals = np.linspace(-0.3, 0.2, ins.size)
    c.dirty = False
    assert c.set(view, memoryview(vals.tobytes()).cast("d"), True, key) == OK
    np.testing.assert_array_equal(c.values[ins], vals)
    assert c.dirty                                   # new inputs: evaluate again
    p = bs["plant"]
    u = p.group("u").start
    view, key = _native([u])
    n = len(logs)
    assert p.set(view, np.array([np.nan]), True, key) == WARNING
    assert any("non-finite value set" in m for _, m in logs[n:])
    assert p.do_step(p.t, 1e-3) == DISCARD            # state unchanged, said why
    assert any("not finite; step discarded" in m for _, m in logs[n:])
    assert p.set(view, np.array([0.0]), True, key) == OK
    t = p.t
    assert p.do_step(t, 1e-3) == OK and p.t == t + 1e-3


@pytest.mark.parametrize("bad", [None, np.nan, np.inf, -np.inf])
def test_all_finite_equals_numpy_on_every_layout(bad):
    rng = np.random.default_rng(3)
    for shape in [(0,), (1,), (33,), (4, 31)]:
        a = rng.standard_normal(shape)
        if bad is not None and a.size:
            a.flat[rng.integers(a.size)] = bad
        for view in (a, a[::-1], a.T, a[..., ::2]):
            assert all_finite(view) == bool(np.isfinite(view).all())
