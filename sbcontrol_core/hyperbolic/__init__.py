"""Hyperbolic class (thesis Ch. 2, Automatica 2023): n x n heterodirectional PDE + nonlinear ODE.

* :class:`HyperbolicSystem` -- system class (2.1) with validation and characteristics (2.4)
* :class:`HyperbolicPlant` -- method-of-characteristics simulator (second order)
* :func:`solve_kernel`, :func:`load_or_solve_kernel` -- backstepping kernel (2.10), cached
* :class:`SolutionBasedController` -- control law (2.21) with the online predictor (2.33)
* :func:`reference_trajectory` -- reference (w_r, x_r, u_r) of (2.6) for tracking
"""
from .controller import SolutionBasedController
from .kernel import BacksteppingKernel, characteristic_residual, load_or_solve_kernel, solve_kernel
from .plant import HyperbolicPlant
from .reference import ReferenceTrajectory, reference_trajectory
from .system import HyperbolicSystem

__all__ = ["HyperbolicSystem", "HyperbolicPlant", "BacksteppingKernel", "solve_kernel",
           "load_or_solve_kernel", "characteristic_residual", "SolutionBasedController",
           "ReferenceTrajectory", "reference_trajectory"]
