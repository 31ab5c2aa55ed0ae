"""Example ``automatica2023``: Irscheid, Deutscher, Gehring, Rudolph, Automatica 148 (2023),
Section 6, without disturbance (d = 0) and without signal model, controlled by the thesis'
minimum-time solution-based state feedback (Ch. 2) or the paper's cascaded variant.

    Lambda(z) = diag(3 + z/2, 5/2 + z/4, -5/2 - z/4, -3 - z/2)
    A(z)      = (62),   Q0 = Q1 = -I_2,
    c(w)      = (e^{w1} - 1, 2 w2 + w3)                                  (63)
    f(w, x-)  = (2 x-2 - w1, (1 + w1^2) x-1 - w2, (1 + w1^2) x-1 - 2 w3)  (64)
    k(w)      = diag((1 + w1^2)^-1, 1) [[0, -6, 2], [-7, 0, 0]] w         (66)
    x_{-,i}(z, 0) = 2/5 sin^2(2 pi i z), x_{+,i}(z, 0) = -2/5 sin^2(2 pi i z),
    w(0) = (0, 1/10, -1/5)                                               (68)

Delta_1^- = 2 ln(7/6) = 0.3083, Delta_2^- = 4 ln(11/10) = 0.3812.

Sampling: the plant sub-step ``plant_h`` defaults to the sample time 2e-3, so that the
actuated boundary value is Q1 x_+(1, t_k) + u_k exactly at every sample.  With a finer
plant the jumps created by the incompatible initial data (u(0) != x_-(1, 0) - Q1 x_+(1, 0))
reach z = 1 between samples, and the held input then lets pulses shorter than one sample
through (|Q0 Q1| = 1: they are neither damped nor amplified); this is the physics of the
sampled loop, visible as spikes in ``inv``.

Measurement: by default (``sensor_average=1``) the plant reports x at the interior sample
points z_j as the average over [z_j - 1/(2M), z_j + 1/(2M)] (a sensor with aperture 1/M).
Point samples of a plant resolved more finely than the samples alias, and the closed loop
is then unstable for small M (M = 30: x_inf ~ 2e3 at t = 3); averaged samples are
stable and accurate for any M (M = 30: median |inv| 5e-6 after t = 1.3).  ``tracking=1`` tracks a planned flat-output
reference (:func:`flat_reference`, :func:`reference`).

The kernel (grid ``kernel_N``) is read from a shipped file (:func:`kernel_file`, e.g.
bundled in the controller FMU; write it with :func:`write_kernel_file` or
``python -m sbcontrol_core.examples.automatica2023 --write-kernel PATH``), else from the
user cache, else solved (~1.5 s at N = 100, ~8 s at N = 200) and cached.
"""
from __future__ import annotations

import os
from dataclasses import replace

import numpy as np

from ..base import KERNEL_N
from . import Parameter, register, resolve_parameters
from ._hyperbolic import hyperbolic_example, kernel_path

__all__ = ["EXAMPLE", "lam", "A", "x0_profile", "system", "kappa", "kappa_tracking", "flat_reference", "reference", "f", "c", "kernel_file", "write_kernel_file", "make_kernel",
           "make_plant", "make_controller", "diagnostics"]

DELTA_MINUS_PAPER = (0.3083, 0.3812)      # paper / issue figures, for the tests
REFERENCE_W_NORM = {0.5: 0.129, 1.0: 0.0715, 2.0: 5.8e-3, 3.0: 3.3e-4}   # paper Fig. of ||w||


def lam(z):
    """Transport speeds (1/s), shape (4, m).

    Parameters
    ----------
    z : (m,) array_like
        Points in [0, 1].

    Returns
    -------
    (4, m) float ndarray
        3 + z/2, 5/2 + z/4, -5/2 - z/4, -3 - z/2.
    """
    z = np.asarray(z, dtype=float)
    return np.array([3.0 + z / 2, 2.5 + z / 4, -2.5 - z / 4, -3.0 - z / 2])


def A(z):
    """In-domain coupling (62), shape (4, 4, m).

    Parameters
    ----------
    z : float or (m,) array_like
        Points in [0, 1].

    Returns
    -------
    (4, 4, m) float ndarray
        Zero diagonal.
    """
    z = np.atleast_1d(np.asarray(z, dtype=float))
    a = np.zeros((4, 4, z.size))
    e1, e2 = 0.3 * np.exp(z / 3), 1.0 / 6 + z / 5
    e3, e4 = 0.25 + z / 2, 0.2 * np.exp(-z / 2)
    a[0, 1], a[0, 3] = e1, -e2
    a[1, 0], a[1, 2] = -e1, -e3
    a[2, 1], a[2, 3] = e3, e4
    a[3, 0], a[3, 2] = e2, -e4
    return a


# The numba functions f, c, kappa (66), flat_reference, kappa_tracking (and REF_FLAT)
# live in _automatica2023_jit and are imported on first use: registering the example
# imports no numba (``sbcontrol list`` stays light); ``automatica2023.f`` etc. still work.
_JIT_NAMES = ("f", "c", "kappa", "flat_reference", "kappa_tracking", "REF_FLAT")


def _jit():
    from . import _automatica2023_jit
    return _automatica2023_jit


def __getattr__(name):
    if name in _JIT_NAMES:
        return getattr(_jit(), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def reference(t0=0.0, t1=4.0, dt=1e-3, N=50):
    """Reference (w_r, x_r, u_r) of (2.6) for the planned flat output on [t0, t1].

    Parameters
    ----------
    t0, t1 : float
        Window (s).
    dt : float
        Time grid step (s).
    N : int
        z grid z_p = p/N.

    Returns
    -------
    ReferenceTrajectory

    Raises
    ------
    SbcontrolError
        See :func:`~sbcontrol_core.hyperbolic.reference.reference_trajectory`.
    """
    from ..hyperbolic.reference import reference_trajectory
    flat = _jit().flat_reference
    return reference_trajectory(system(), lambda t: flat(t)[0], lambda t: flat(t)[1],
                                t0, t1, dt=dt, N=N)


def _kappa_of(params):
    return _jit().kappa_tracking if int(params["tracking"]) else _jit().kappa


def _w_reference(params):
    """w_r(t) of the planned flat output with ``tracking=1``, else None (w_r = 0)."""
    if not int(resolve_parameters(EXAMPLE, params)["tracking"]):
        return None
    flat = _jit().flat_reference
    return lambda t: flat(float(t))[0]


_SYSTEM = None


def system():
    """The :class:`HyperbolicSystem` of paper Section 6 (built once).

    Returns
    -------
    HyperbolicSystem
        n_- = n_+ = 2, n_w = 3, G = I; the same object on every call.
    """
    global _SYSTEM
    if _SYSTEM is None:
        from ..hyperbolic.system import HyperbolicSystem
        j = _jit()
        _SYSTEM = HyperbolicSystem(2, 2, lam, A, -np.eye(2), -np.eye(2), j.f, j.c, n_w=3, n_d=0,
                                   G=np.eye(2), c_depends_on_xm0=False, name="automatica2023")
    return _SYSTEM


def x0_profile(amplitude=0.4):
    """Initial profile (68a) as a callable z -> (4, m).

    Parameters
    ----------
    amplitude : float
        a in x_{-,i} = a sin^2(2 pi i z), x_{+,i} = -a sin^2(2 pi i z) (0.4 in (68a)).

    Returns
    -------
    callable
        ``x0(z)`` for z of shape (m,) returns (4, m).
    """
    def x0(z):
        z = np.asarray(z, dtype=float)
        s1 = amplitude * np.sin(2 * np.pi * z) ** 2
        s2 = amplitude * np.sin(4 * np.pi * z) ** 2
        return np.array([s1, s2, -s1, -s2])
    return x0


def kernel_file(N=KERNEL_N):
    """Path of the shipped kernel ``.npz`` for grid N (``$SBCONTROL_KERNEL_DIR`` or the package
    ``examples/data`` folder); it may not exist, then the cache or a solve is used.

    Parameters
    ----------
    N : int
        Kernel grid.

    Returns
    -------
    str
    """
    return kernel_path("automatica2023", N)


def make_kernel(N=KERNEL_N):
    """The backstepping kernel (2.10) of the example on grid N (shipped/cached/solved).

    Parameters
    ----------
    N : int

    Returns
    -------
    BacksteppingKernel

    Raises
    ------
    KernelError
        The kernel had to be solved and the solve failed.
    """
    from ..hyperbolic.kernel import load_or_solve_kernel
    return load_or_solve_kernel(system(), int(N), shipped=kernel_file(N))


def write_kernel_file(path=None, N=KERNEL_N):
    """Solve (or load) the kernel and write it to ``path`` (default :func:`kernel_file`).

    Parameters
    ----------
    path : str, optional
    N : int

    Returns
    -------
    str
        The path written.
    """
    path = path or kernel_file(N)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    make_kernel(N).save(path)
    return path


EXAMPLE = register(replace(hyperbolic_example(
    "automatica2023",
    "4x4 heterodirectional hyperbolic PDE + nonlinear 3-state ODE (Automatica 2023, Sec. 6, d=0)",
    system, None, w0=(0.0, 0.1, -0.2), n_minus=2, x0=lambda p: x0_profile(p["x0_amplitude"]),
    x0_amplitude=0.4, kappa_of=_kappa_of,
    extra_parameters=(
        Parameter("tracking", 0, "1: track the planned flat-output reference (kappa_tracking), "
                  "0: stabilise w = 0 with k(w) (66)", target="both", lower=0, upper=1,
                  integer=True),),
    t_end=3.0, dt=2e-3, M=400), w_reference=_w_reference))


def make_plant(params):
    """MOC plant with initial data (68); missing parameters take their defaults.

    Parameters
    ----------
    params : dict or None
        Parameter overrides; missing ones take their defaults (validated).

    Returns
    -------
    HyperbolicPlant

    Raises
    ------
    SbcontrolError
        A rejected parameter.
    """
    return EXAMPLE.make_plant(resolve_parameters(EXAMPLE, params))


def make_controller(params, M):
    """Solution-based controller on M+1 samples per component (defaults filled in).

    Parameters
    ----------
    params : dict or None
        Parameter overrides; missing ones take their defaults (validated).
    M : int
        The controller sees the PDE at z_j = j/M, j = 0..M.

    Returns
    -------
    HyperbolicController

    Raises
    ------
    SbcontrolError
        A rejected parameter or M.
    """
    return EXAMPLE.make_controller(resolve_parameters(EXAMPLE, params), M)


def diagnostics(t, outputs, u, params):
    """inv = x_-(0, t) - kappa(t, w(t)) from the plant outputs; zero for t > Delta_2^-
    in continuous time (the sampled loop: small, see the module docstring).

    Parameters
    ----------
    t : float
        Time (s).
    outputs : PlantOutputs
    u : (2,) array_like
        Input (unused by this example).
    params : dict or None
        Parameter overrides; missing ones take their defaults (validated).

    Returns
    -------
    dict
        ``inv[1]``, ``inv[2]`` -> float.
    """
    return EXAMPLE.diagnostics(t, outputs, u, resolve_parameters(EXAMPLE, params))


if __name__ == "__main__":   # pragma: no cover
    import argparse
    ap = argparse.ArgumentParser(description="write the shipped kernel file of automatica2023")
    ap.add_argument("--write-kernel", metavar="PATH", default=None)
    ap.add_argument("--N", type=int, default=KERNEL_N)
    a = ap.parse_args()
    print(write_kernel_file(a.write_kernel, a.N))
