"""Hyperbolic class (thesis Ch. 2, Automatica 2023): n x n heterodirectional PDE + nonlinear ODE.

* :class:`HyperbolicSystem` -- system class (2.1) with validation and characteristics (2.4)
* :class:`HyperbolicPlant` -- method-of-characteristics simulator (second order)
* :func:`solve_kernel`, :func:`load_or_solve_kernel` -- backstepping kernel (2.10), cached
* :class:`HyperbolicController` -- the solution-based control law (2.21) with the online
  predictor (2.33)
* :func:`reference_trajectory` -- reference (w_r, x_r, u_r) of (2.6) for tracking

Output regulation (Automatica 2023, observer equations reconstructed in
``docs/automatica2023_observer.md``):

* :class:`SignalModel`, :class:`SignalSource` -- signal model (4) and one realisation v(t)
* :func:`solve_centre_manifold` -- gamma(v) of the regulator equations (21), (22)
* :class:`StateFeedbackRegulator` -- regulator (31) (Theorem 12)
* :func:`solve_observer_kernel` -- observer kernel (38); :class:`PDEObserver` (32),
  :class:`LinearReferenceObserver` (5), :class:`RetardedObserver` (43), (55), (56)
* :class:`OutputFeedbackRegulator` -- regulator (59), (60) from eta and r (Theorem 16)
"""
from .controller import HyperbolicController, SolutionBasedController
from .kernel import BacksteppingKernel, characteristic_residual, load_or_solve_kernel, solve_kernel
from .observer import LinearReferenceObserver, PDEObserver, RetardedObserver
from .observer_kernel import ObserverKernel, load_or_solve_observer_kernel, solve_observer_kernel
from .plant import HyperbolicPlant
from .reference import ReferenceTrajectory, reference_trajectory
from .regulator import OutputFeedbackRegulator, StateFeedbackRegulator, solve_centre_manifold
from .signal_model import SignalModel, SignalSource
from .system import HyperbolicSystem

__all__ = ["HyperbolicSystem", "HyperbolicPlant", "BacksteppingKernel", "solve_kernel",
           "load_or_solve_kernel", "characteristic_residual", "HyperbolicController",
           "SolutionBasedController",
           "ReferenceTrajectory", "reference_trajectory", "SignalModel", "SignalSource",
           "solve_centre_manifold", "StateFeedbackRegulator", "OutputFeedbackRegulator",
           "ObserverKernel", "solve_observer_kernel", "load_or_solve_observer_kernel",
           "PDEObserver", "LinearReferenceObserver", "RetardedObserver"]
