"""sbcontrol_core: solution-based boundary control of PDE-ODE systems.

Numerics only (no FMI import).  Parabolic class: :mod:`sbcontrol_core.parabolic`
(thesis Ch. 3, CSL 2024); hyperbolic class: :mod:`sbcontrol_core.hyperbolic`
(thesis Ch. 2, Automatica 2023).  Examples: :mod:`sbcontrol_core.examples`.
"""
from .base import Controller, Plant, SbcontrolError

__version__ = "0.1.0"
__all__ = ["Controller", "Plant", "SbcontrolError", "__version__"]
