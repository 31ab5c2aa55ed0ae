"""The peers' reaction-diffusion problem (pyinduct rad_eq, PDEControlGym): n_w = 0.

    x_t = x_zz + 20 x,  x(0, t) = 0,  x(1, t) = u(t) = ∫_0^1 k(1, ζ) x(ζ, t) dζ

with the Bessel kernel (A.21b) (the solution-based controller with y_r = 0 is the
backstepping controller, thesis A.1.2) and x(z, 0) = T⁻¹[sin(πz)].  Then
T[x] solves the target heat equation from sin(πz), so the exact closed-loop
solution is x(z, t) = e^{-π² t} x(z, 0) (T linear and time-invariant).

``rd-dirichlet-tracking``: the same plant, the flat output y = ∂z x(0, t) tracks
a Gevrey step 0 -> 1 on [0.5, 2] s; the tracking error is then exactly
e_y(t) = ∂z x̃(0, t) = π e^{-π² t} (target system (3.8), A.12).
"""
from __future__ import annotations

import numpy as np

from . import Diagnostic, register
from ._parabolic import inverse_profile, rd_example

__all__ = ["R", "x0", "exact_solution", "EXAMPLE", "TRACKING"]

R = 20.0
x0 = inverse_profile(R, "dirichlet", lambda z: np.sin(np.pi * z))
_x0_cache = {}


def _x0_inf():
    if "inf" not in _x0_cache:
        _x0_cache["inf"] = float(np.max(np.abs(x0(np.linspace(0.0, 1.0, 2001)))))
    return _x0_cache["inf"]


def __getattr__(name):
    """``X0_INF`` = ||x0||_inf on a fine grid, computed on first use (not at import)."""
    if name == "X0_INF":
        return _x0_inf()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def exact_solution(t, z):
    """x(z, t) = e^{-π² t} T⁻¹[sin(πz)] of the continuous-time closed loop.

    Parameters
    ----------
    t : float
        Time (s).
    z : float or array_like
        Points in [0, 1].

    Returns
    -------
    float ndarray
        Of the shape of ``z``.
    """
    return np.exp(-np.pi ** 2 * t) * x0(z)


def _x0_at(M):
    v = _x0_cache.get(M)
    if v is None:
        v = _x0_cache[M] = x0(np.arange(M + 1) / M)
    return v


def _exact_error(t, out, u, p):
    # e_exact = max_j |x(z_j, t) - x_exact(z_j, t)| / ||x0||_inf  (valid for r = 20)
    x = np.asarray(out["x"], dtype=float).reshape(-1)
    M = x.size - 1
    ref = np.exp(-np.pi ** 2 * t) * _x0_at(M)
    return {"e_exact": float(np.max(np.abs(x - ref)) / _x0_inf()), "y": float(out["y"][0])}


EXAMPLE = register(rd_example(
    "rd-dirichlet", "peers' problem: x_t = x_zz + 20x, x(0)=0, x(1)=u=int k(1,.)x, "
    "x0 = T^-1[sin(pi z)], exact solution e^(-pi^2 t) x0", "dirichlet", R, x0,
    diagnostics=_exact_error, diagnostic_info=(
        Diagnostic("e_exact", r"\|x - x_\mathrm{exact}\|_\infty / \|x_0\|_\infty",
                   kind="error", description="error to the exact closed-loop solution"),
        Diagnostic("y", "y", kind="signal", description="flat output"))))

TRACKING = register(rd_example(
    "rd-dirichlet-tracking", "rd-dirichlet with d/dz x(0,t) tracking a Gevrey step 0 -> 1 "
    "on [0.5, 2] s", "dirichlet", R, x0, reference=(0.0, 1.0, 1.5, 1.1, 0.5)))
