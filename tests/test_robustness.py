"""Core robustness: bounded work per step, commit only after success, no subnormals."""
import numpy as np
import pytest

from sbcontrol_core.base import MAX_SUBSTEPS, StepRejected
from sbcontrol_core.examples import automatica2023 as hyp
from sbcontrol_core.examples import get_example, resolve_parameters


def _par_plant():
    ex = get_example("csl2024")
    return ex.make_plant(resolve_parameters(ex))


@pytest.mark.parametrize("make, u, h", [(_par_plant, [0.0], 1e-3),
                                        (lambda: hyp.make_plant({}), [0.0, 0.0], 2e-3)])
def test_huge_step_is_refused_and_loses_nothing(make, u, h):
    p = make()
    before = p.get_state()
    with pytest.raises(StepRejected, match="sub-steps"):
        p.step(u, h * (MAX_SUBSTEPS + 1))       # refused before any allocation or work
    after = p.get_state()
    for k in before:
        np.testing.assert_array_equal(np.asarray(after[k]), np.asarray(before[k]))
    p.step(u, h)                                  # still usable


def test_failed_hyperbolic_step_leaves_the_state_unchanged():
    p = hyp.make_plant({})
    p.step([0.1, 0.0], 2e-3)
    before = p.get_state()
    real = p._substep
    calls = []

    def failing(u):                               # an internal failure after one sub-step
        real(u)
        calls.append(1)
        if len(calls) == 2:
            p.X[:] = np.nan
            raise RuntimeError("simulated failure inside the step")
    p._substep = failing
    with pytest.raises(RuntimeError, match="simulated failure"):
        p.step([0.1, 0.0], 6e-3)
    del p._substep
    after = p.get_state()
    for k in before:
        np.testing.assert_array_equal(np.asarray(after[k]), np.asarray(before[k]))


def _no_subnormal(a):
    a = np.abs(np.asarray(a, dtype=float))
    return bool(np.all((a == 0) | (a >= 1e-200)))


def test_states_never_become_subnormal():
    p = hyp.make_plant({})
    p.X[:] = 4.9e-323
    p.w[:] = 1e-310
    p.step([0.0, 0.0], 2e-3)
    assert _no_subnormal(p.X) and _no_subnormal(p.w)
    q = _par_plant()
    q.v[:] = 1e-315
    q.w[:] = 1e-315
    q.step([0.0], 1e-3)
    assert _no_subnormal(q.v) and _no_subnormal(q.w)


def test_subnormal_controller_inputs_act_as_zero():
    c = hyp.make_controller({}, 40)
    w = np.array([1e-320, 2e-321, -3e-322])
    x = np.full((4, 41), 4.9e-323)
    np.testing.assert_array_equal(c.control(1.0, w, x), c.control(1.0, 0 * w, 0 * x))


def _hyp_open_loop(plant_h, step, T=0.6, **kw):
    p = hyp.make_plant({"plant_h": plant_h, "sensor_average": 0, **kw})
    for _ in range(int(round(T / step))):
        p.step(np.zeros(2), step)
    return p


def test_hyperbolic_plant_accepts_any_step():
    """Smooth open-loop data: a 2 ms plant driven with 1 ms steps runs on 1 ms grids and
    agrees with a 1 ms plant (up to the one-time cubic interpolation of the state); a step
    that is no multiple (3 ms -> two 1.5 ms sub-steps) lands between the 1 ms and 2 ms
    results' accuracy against a fine reference; the state round trip covers the grid."""
    ref = _hyp_open_loop(2.5e-4, 2.5e-4).outputs(24)
    fine = _hyp_open_loop(1e-3, 1e-3).outputs(24)
    coarse = _hyp_open_loop(2e-3, 2e-3).outputs(24)
    driven = _hyp_open_loop(2e-3, 1e-3)
    assert driven.h == 1e-3
    np.testing.assert_allclose(driven.outputs(24).w, fine.w, atol=1e-7)
    np.testing.assert_allclose(driven.outputs(24).x, fine.x, atol=1e-6)
    odd = _hyp_open_loop(2e-3, 3e-3)
    assert odd.h == pytest.approx(1.5e-3)
    err = {name: np.max(np.abs(o.w - ref.w)) for name, o in
           (("1ms", fine), ("1.5ms", odd.outputs(24)), ("2ms", coarse))}
    assert err["1ms"] < err["1.5ms"] < err["2ms"], err
    # snapshot on the 1.5 ms grids restores into a plant on its nominal grids
    other = hyp.make_plant({"plant_h": 2e-3, "sensor_average": 0})
    other.set_state(odd.get_state())
    np.testing.assert_array_equal(other.outputs(24).x, odd.outputs(24).x)
    odd.reset()
    assert odd.h == 2e-3 and odd.t == 0.0


def test_hyperbolic_step_below_the_smallest_substep_is_refused_cleanly():
    p = hyp.make_plant({"plant_h": 2e-3})
    before = p.get_state()
    with pytest.raises(StepRejected, match="smaller h"):
        p.step([0.0, 0.0], 1e-5)
    after = p.get_state()
    np.testing.assert_array_equal(after["X"], before["X"])
    p.step([0.0, 0.0], 2e-3 / 16)               # the smallest accepted step
