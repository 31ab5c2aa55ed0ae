"""Thesis Section 3.1: x_t = x_zz + r x, ∂z x(0, t) = 0, x(1, t) = u(t), no ODE.

r = 10 > π²/4: the open loop is unstable.  The flat output y = x(0, t) tracks a
Gevrey step 0 -> 1 on [0.5, 2] s by the solution-based controller u = χ(1, t)
(3.9) with χ from (3.7): the series (3.3) of y_r as feedforward plus the
backstepping integral (3.11).  x(z, 0) = T⁻¹[cos(πz/2) - 0.5 cos(3πz/2)], so the
tracking error is exactly e_y(t) = x̃(0, t) = e^{-π² t/4} - 0.5 e^{-9π² t/4}
(the first two modes of the target system (3.8)).
"""
from __future__ import annotations

import numpy as np

from . import register
from ._parabolic import inverse_profile, rd_example

__all__ = ["R", "MODES", "x0", "EXAMPLE"]

R = 10.0
MODES = ((1.0, 0.5 * np.pi), (-0.5, 1.5 * np.pi))     # (b_n, μ_n): x̃0 = Σ b_n cos(μ_n z)
x0 = inverse_profile(R, "neumann",
                     lambda z: sum(b * np.cos(mu * z) for b, mu in MODES))

EXAMPLE = register(rd_example(
    "thesis-rd", "thesis 3.1: x_t = x_zz + 10x, Neumann at z=0, x(0,t) tracks a Gevrey "
    "step 0 -> 1 on [0.5, 2] s", "neumann", R, x0, reference=(0.0, 1.0, 1.5, 1.1, 0.5)))
