"""Plain Python f, c, kappa are compiled by numba (no hand-written numba code needed),
fall back to Python with a warning when numba cannot compile them, and one predictor
is shared by every controller built from the same functions (no per-instance compile)."""
import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

from sbcontrol_core.hyperbolic import HyperbolicSystem, SolutionBasedController, solve_kernel
from sbcontrol_core.hyperbolic.predictor import _FallbackPredictor


def _f(w, xm0, d):
    return np.array([w[0] + xm0[0]])


def _c(w, xm0, d):
    return np.array([np.sin(w[0])])


def _kappa(t, w):
    return np.array([-3.0 * w[0]])


class _Gains:
    gain = -3.0


_GAINS = _Gains()


def _kappa_unjittable(t, w):
    return np.array([_GAINS.gain * w[0]])   # a plain Python object: numba cannot type it


@pytest.fixture(scope="module")
def system_and_kernel():
    s = HyperbolicSystem(1, 1, lam=[2.0, -1.5], A=[[0.0, 0.3], [0.2, 0.0]], Q0=[[0.5]],
                         Q1=[[-0.4]], f=_f, c=_c, n_w=1, c_depends_on_xm0=False)
    return s, solve_kernel(s, 40)


def _inputs(M):
    z = np.arange(M + 1) / M
    return np.array([0.3]), np.vstack([0.2 * np.sin(np.pi * z), -0.1 * z])


def test_plain_functions_are_compiled_and_shared(system_and_kernel):
    s, ker = system_and_kernel
    a = SolutionBasedController(s, _kappa, 40, kernel=ker)
    b = SolutionBasedController(s, _kappa, 40, kernel=ker)
    assert a._predict is b._predict                        # one predictor per functions
    assert isinstance(a._predict, _FallbackPredictor)
    assert isinstance(a._predict._fn, CPUDispatcher)        # compiled at construction
    w, x = _inputs(40)
    np.testing.assert_array_equal(a.control(0.1, w, x), b.control(0.1, w, x))


def test_uncompilable_kappa_falls_back_to_python_with_a_warning(system_and_kernel):
    s, ker = system_and_kernel
    with pytest.warns(RuntimeWarning, match="numba could not compile"):
        slow = SolutionBasedController(s, _kappa_unjittable, 40, kernel=ker)
    fast = SolutionBasedController(s, _kappa, 40, kernel=ker)
    w, x = _inputs(40)
    np.testing.assert_allclose(slow.control(0.1, w, x), fast.control(0.1, w, x),
                               rtol=1e-12, atol=1e-14)
