"""Shared builder of the hyperbolic examples (thesis Ch. 2, Automatica 2023).

``hyperbolic_example(...)`` turns a :class:`~sbcontrol_core.hyperbolic.HyperbolicSystem`,
an ODE feedback ``kappa(t, w)`` and initial data into an :class:`Example` with the
standard parameters of this class (plant sub-step, sensor model, kernel grid,
predictor step and variant), the diagnostic ``inv = x_-(0, t) - kappa(t, w(t))``
and a kernel file bundled into the controller FMU.  Defaults live only in the
:class:`Parameter` objects.
"""
from __future__ import annotations

import os
from typing import Callable

import numpy as np

from . import Diagnostic, Example, Parameter

# The numerics (scipy, numba) are imported by the builders when a loop is built, never
# when an example is registered: `sbcontrol list`, `show` and input errors stay light.

__all__ = ["hyperbolic_example", "kernel_path", "bundle_kernel", "W0_MAX", "X0_MAX"]

# Ranges of the initial data (every parameter has one; `sbcontrol show` prints them): the
# ODE of the examples carries e^{w1} and (1 + w1^2) x_-, so |w0|, |x0| of order 1.
W0_MAX = 2.0
X0_MAX = 2.0


def kernel_path(name: str, N: int, folder: str | None = None) -> str:
    """Shipped kernel file of example ``name`` on grid N: ``folder`` or
    ``$SBCONTROL_KERNEL_DIR`` or this package's ``data`` folder (it may not exist;
    then the user cache or a solve is used)."""
    folder = (folder or os.environ.get("SBCONTROL_KERNEL_DIR")
              or os.path.join(os.path.dirname(__file__), "data"))
    return os.path.join(folder, f"{name.replace('-', '_')}_kernel_N{int(N)}.npz")


def bundle_kernel(name: str, core_dir: str, N: int, make: Callable) -> str:
    """Write the kernel ``make()`` of example ``name`` on grid N into the staged copy
    ``core_dir`` of ``sbcontrol_core`` in an FMU (where :func:`kernel_path` finds it)."""
    path = kernel_path(name, N, os.path.join(core_dir, "examples", "data"))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    make().save(path)
    return path


def hyperbolic_example(name: str, description: str, system: Callable, kappa: Callable,
                       w0: tuple, x0: Callable, *, kernel_N: int = 100, plant_h: float = 2e-3,
                       dtau: float = 2e-3, x0_amplitude: float | None = None,
                       extra_parameters: tuple = (), kappa_of: Callable | None = None,
                       t_end: float = 3.0, dt: float = 2e-3, M: int = 400,
                       sample_note: str | None = None, n_minus: int | None = None) -> Example:
    """Build an :class:`Example` of the hyperbolic class.

    Parameters
    ----------
    system : callable
        ``system() -> HyperbolicSystem`` (built once by the caller and cached).
    kappa : callable
        ``kappa(t, w) -> (n_-,)``, the ODE feedback (Assumption 2.2).
    w0 : tuple
        Default initial ODE state.
    x0 : callable
        ``x0(params) -> (z -> (n, m))``: the initial PDE profile for the parameters.
    x0_amplitude : float, optional
        Adds a parameter ``x0_amplitude`` (passed to ``x0`` through the parameters).
    kappa_of : callable, optional
        ``kappa_of(params) -> kappa`` when a parameter selects the feedback (default:
        always ``kappa``).
    n_minus : int, optional
        Number of x_- components (the diagnostics ``inv[i]``); given, registering the
        example builds no system (default: ``system().n_minus``).
    """
    kappa_of = kappa_of or (lambda params: kappa)
    params = (
        Parameter("w0", tuple(w0), "initial ODE state w(0)", target="plant",
                  lower=-W0_MAX, upper=W0_MAX),
        *((Parameter("x0_amplitude", x0_amplitude, "amplitude of the initial PDE profile",
                     target="plant", lower=-X0_MAX, upper=X0_MAX),) if x0_amplitude is not None else ()),
        Parameter("lambda_factor", 1.0, "the plant's transport speeds are lambda_factor * "
                  "Lambda(z) (model error: the controller assumes 1)", target="plant",
                  lower=0.1, upper=10.0, physical=True),
        Parameter("plant_h", plant_h, "nominal plant sub-step (s), second order; unset: the "
                  "sample time; any communication step >= plant_h/16 is accepted",
                  unit="s", target="plant", lower=1e-5, upper=0.1, step="free"),
        Parameter("sensor_average", 1, "1: the plant reports x averaged over the sample cells "
                  "(anti-aliasing sensor, robust for any M), 0: point samples (needs M >= ~200)",
                  target="plant", lower=0, upper=1, integer=True),
        Parameter("kernel_N", kernel_N, "backstepping kernel grid N (solve ~1.3 s at 100, "
                  "~8 s at 200, growing ~N^3)", target="controller", lower=8, upper=400,
                  integer=True),
        Parameter("dtau", dtau, "predictor step (s), second order (Heun); unset: the sample "
                  "time", unit="s", target="controller", lower=1e-5, upper=0.05, step="free"),
        Parameter("cascaded", 0, "1: paper's cascaded variant (15), 0: thesis minimum-time "
                  "variant", target="controller", lower=0, upper=1, integer=True),
        *extra_parameters,
        Parameter("euler", 0, "1: the paper's explicit Euler predictor (first order) instead "
                  "of Heun + trapezoid (second order)", target="controller", lower=0, upper=1,
                  integer=True),
        Parameter("average", 1, "1: average the state over the predictor cells "
                  "(anti-aliasing)", target="controller", lower=0, upper=1, integer=True),
    )

    def make_kernel(p):
        from ..hyperbolic.kernel import load_or_solve_kernel
        N = int(p["kernel_N"])
        return load_or_solve_kernel(system(), N, shipped=kernel_path(name, N))

    scaled = {}

    def plant_system(p):
        """system() with its speeds times ``lambda_factor`` (built once per factor)."""
        factor = float(p["lambda_factor"])
        if factor == 1.0:
            return system()
        if factor not in scaled:
            s = system()
            from ..hyperbolic.system import HyperbolicSystem
            scaled[factor] = HyperbolicSystem(
                s.n_minus, s.n_plus, lambda z: factor * s.lam(z), s.A, s.Q0, s.Q1, s.f, s.c,
                s.n_w, s.n_d, s.G, s.g, s.c_depends_on_xm0, s.name)
        return scaled[factor]

    def make_plant(p):
        from ..hyperbolic.plant import HyperbolicPlant
        return HyperbolicPlant(plant_system(p), p["w0"], x0(p), h=p["plant_h"],
                               sensor_average=bool(p["sensor_average"]))

    def make_controller(p, M):
        from ..hyperbolic.controller import SolutionBasedController
        tracking = "_tracking" if ("tracking" in p and int(p["tracking"])) else ""
        return SolutionBasedController(system(), kappa_of(p), M, kernel=make_kernel(p),
                                       dtau=p["dtau"], cascaded=bool(p["cascaded"]),
                                       average=bool(p["average"]),
                                       scheme="euler" if int(p["euler"]) else "heun",
                                       tag=name.replace("-", "_") + tracking)

    def diagnostics(t, outputs, u, p):
        """inv = x_-(0, t) - kappa(t, w(t)), zero after the convergence time."""
        k = np.asarray(kappa_of(p)(float(t), np.asarray(outputs["w"], dtype=float)))
        y = np.asarray(outputs["y"], dtype=float)
        return {f"inv[{i + 1}]": float(y[i] - k[i]) for i in range(y.size)}

    def bundle_data(core_dir, p):
        """Write the kernel for ``p["kernel_N"]`` into the staged package of an FMU."""
        return bundle_kernel(name, core_dir, int(p["kernel_N"]), lambda: make_kernel(p))

    n_minus = system().n_minus if n_minus is None else int(n_minus)
    note = sample_note if sample_note is not None else (
        " (interior z_j: average over [z_j - 1/(2M), z_j + 1/(2M)] when sensor_average = 1, "
        "the default)")
    return Example(name=name, description=description, parameters=params,
                   make_plant=make_plant, make_controller=make_controller,
                   diagnostics=diagnostics,
                   diagnostic_names=tuple(f"inv[{i + 1}]" for i in range(n_minus)),
                   diagnostic_info=tuple(
                       Diagnostic(f"inv[{i}]", rf"x_{{-,{i}}}(0,t) - \kappa_{{{i}}}(t,w)",
                                  kind="error", description="decoupling invariant (2.19)")
                       for i in range(1, n_minus + 1)),
                   t_end=t_end, dt=dt, M=M, bundle_data=bundle_data, sample_note=note,
                   make_system=lambda p: system(), make_kappa=kappa_of,
                   x0=None)
