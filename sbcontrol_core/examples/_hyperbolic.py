"""Shared builder of the hyperbolic examples (thesis Ch. 2, Automatica 2023).

:func:`hyperbolic_parameters` makes the standard parameters of this class (initial data,
model error in the speeds, plant sub-step, sensor model, kernel grid, predictor step and
variant), :class:`HyperbolicParts` the core objects they select (kernel, plant,
controller options, the kernel file bundled into an FMU), and
``hyperbolic_example(...)`` turns a :class:`~sbcontrol_core.hyperbolic.HyperbolicSystem`,
an ODE feedback ``kappa(t, w)`` and initial data into an :class:`Example` with the
solution-based controller and the diagnostic ``inv = x_-(0, t) - kappa(t, w(t))``.
Examples with a controller of their own (automatica2023-regulation) use the first two.
The defaults live only in the :class:`Parameter` objects.
"""
from __future__ import annotations

import os
from typing import Callable

import numpy as np

from ..base import KERNEL_N
from . import Diagnostic, Example, Parameter

# The numerics (scipy, numba) are imported by the builders when a loop is built, never
# when an example is registered: `sbcontrol list`, `show` and input errors stay light.

__all__ = ["hyperbolic_example", "hyperbolic_parameters", "HyperbolicParts", "kernel_path", "bundle_kernel", "W0_MAX", "X0_MAX"]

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


def hyperbolic_parameters(w0: tuple, *, x0_amplitude: float | None = None,
                          kernel_N: int = KERNEL_N, plant_h: float = 2e-3, dtau: float = 2e-3,
                          cascaded: int = 0, extra_parameters: tuple = ()) -> tuple:
    """The standard parameters of a hyperbolic example (the defaults of this class live
    here and in the arguments only).

    Parameters
    ----------
    w0 : tuple
        Default initial ODE state (parameter ``w0``).
    x0_amplitude : float, optional
        Adds the parameter ``x0_amplitude`` with this default.
    kernel_N : int
        Default backstepping kernel grid.
    plant_h, dtau : float
        Default plant sub-step and predictor step (s).
    cascaded : {0, 1}
        Default decoupling variant.
    extra_parameters : tuple of Parameter
        The example's own parameters, placed after ``cascaded``.

    Returns
    -------
    tuple of Parameter
        ``w0``, [``x0_amplitude``], ``lambda_factor``, ``plant_h``, ``sensor_average``,
        ``kernel_N``, ``dtau``, ``cascaded``, the extra ones, ``euler``, ``average``.
    """
    return (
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
        Parameter("cascaded", int(cascaded), "1: paper's cascaded decoupling (15)/(26a), "
                  "0: thesis minimum-time variant", target="controller", lower=0, upper=1,
                  integer=True),
        *extra_parameters,
        Parameter("euler", 0, "1: the paper's explicit Euler predictor (first order) instead "
                  "of Heun + trapezoid (second order)", target="controller", lower=0, upper=1,
                  integer=True),
        Parameter("average", 1, "1: average the state over the predictor cells "
                  "(anti-aliasing)", target="controller", lower=0, upper=1, integer=True),
    )


class HyperbolicParts:
    """The core objects every hyperbolic example builds from the parameters of
    :func:`hyperbolic_parameters` (``params``: resolved parameter values).

    Parameters
    ----------
    system : callable
        ``system() -> HyperbolicSystem`` (built once by the caller and cached).
    kernel_name : str
        Name of the shipped kernel file (:func:`kernel_path`); examples on the same
        Lambda, A, Q0, Q1 share one.
    """

    def __init__(self, system: Callable, kernel_name: str):
        self.system = system
        self.kernel_name = kernel_name
        self._scaled = {}

    def kernel(self, params):
        """The backstepping kernel (2.10) on grid ``params["kernel_N"]`` (shipped, cached
        or solved)."""
        from ..hyperbolic.kernel import load_or_solve_kernel
        N = int(params["kernel_N"])
        return load_or_solve_kernel(self.system(), N, shipped=kernel_path(self.kernel_name, N))

    def plant_system(self, params):
        """system() with its speeds times ``lambda_factor`` (built once per factor)."""
        factor = float(params["lambda_factor"])
        if factor == 1.0:
            return self.system()
        if factor not in self._scaled:
            s = self.system()
            from ..hyperbolic.system import HyperbolicSystem
            self._scaled[factor] = HyperbolicSystem(
                s.n_minus, s.n_plus, lambda z: factor * s.lam(z), s.A, s.Q0, s.Q1, s.f, s.c,
                s.n_w, s.n_d, s.G, s.g, s.c_depends_on_xm0, s.name)
        return self._scaled[factor]

    def plant(self, params, x0, **options):
        """The MOC plant of :meth:`plant_system` from ``w0``, ``x0`` (z -> (n, m)),
        ``plant_h`` and ``sensor_average``; ``options`` go to
        :class:`~sbcontrol_core.hyperbolic.plant.HyperbolicPlant` (e.g. ``d``)."""
        from ..hyperbolic.plant import HyperbolicPlant
        return HyperbolicPlant(self.plant_system(params), params["w0"], x0, h=params["plant_h"],
                               sensor_average=bool(params["sensor_average"]), **options)

    def controller_options(self, params):
        """Keyword arguments of the solution-based controllers (and the regulators built
        on them): ``kernel``, ``dtau``, ``cascaded``, ``average``, ``scheme``."""
        return dict(kernel=self.kernel(params), dtau=params["dtau"],
                    cascaded=bool(params["cascaded"]), average=bool(params["average"]),
                    scheme="euler" if int(params["euler"]) else "heun")

    def bundle_data(self, core_dir, params):
        """Write the kernel for ``params["kernel_N"]`` into the staged package of an FMU."""
        return bundle_kernel(self.kernel_name, core_dir, int(params["kernel_N"]),
                             lambda: self.kernel(params))


def hyperbolic_example(name: str, description: str, system: Callable, kappa: Callable,
                       w0: tuple, x0: Callable, *, kernel_N: int = KERNEL_N, plant_h: float = 2e-3,
                       dtau: float = 2e-3, x0_amplitude: float | None = None,
                       extra_parameters: tuple = (), kappa_of: Callable | None = None,
                       t_end: float = 3.0, dt: float = 2e-3, M: int = 400,
                       sample_note: str | None = None, n_minus: int | None = None) -> Example:
    """Build an :class:`Example` of the hyperbolic class: the parameters of
    :func:`hyperbolic_parameters`, the core objects of :class:`HyperbolicParts`, the
    solution-based controller and the diagnostic ``inv``.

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

    Returns
    -------
    Example
    """
    kappa_of = kappa_of or (lambda params: kappa)
    params = hyperbolic_parameters(w0, x0_amplitude=x0_amplitude, kernel_N=kernel_N,
                                   plant_h=plant_h, dtau=dtau, extra_parameters=extra_parameters)
    parts = HyperbolicParts(system, name)

    def make_plant(p):
        return parts.plant(p, x0(p))

    def make_controller(p, M):
        from ..hyperbolic.controller import HyperbolicController
        tracking = "_tracking" if ("tracking" in p and int(p["tracking"])) else ""
        return HyperbolicController(system(), kappa_of(p), M, tag=name.replace("-", "_") + tracking,
                                    **parts.controller_options(p))

    def diagnostics(t, outputs, u, p):
        """inv = x_-(0, t) - kappa(t, w(t)), zero after the convergence time."""
        k = np.asarray(kappa_of(p)(float(t), np.asarray(outputs["w"], dtype=float)))
        y = np.asarray(outputs["y"], dtype=float)
        return {f"inv[{i + 1}]": float(y[i] - k[i]) for i in range(y.size)}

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
                   t_end=t_end, dt=dt, M=M, bundle_data=parts.bundle_data, sample_note=note,
                   make_system=lambda p: system(), make_kappa=kappa_of,
                   x0=None)
