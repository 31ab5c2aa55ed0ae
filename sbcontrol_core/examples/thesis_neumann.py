"""Thesis Section 3.3: the CSL ODE and κ with a Neumann boundary at z = 0.

The ODE is driven by y = x(0, t) instead of x_z(0, t); x(z, 0) = sin³(2πz)
satisfies x_z(0) = 0.  Target system decay rate π²/4.
"""
from __future__ import annotations

from . import register
from ._parabolic import parabolic_example
from .csl2024 import f, make_kappa

__all__ = ["EXAMPLE"]

EXAMPLE = register(parabolic_example(
    "thesis-neumann", "thesis 3.3: ODE (29) with Neumann boundary at z=0, r=20",
    f, make_kappa, boundary0="neumann"))
