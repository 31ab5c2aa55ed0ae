"""Continuous-state view of a plant for the FMI 3.0 model-exchange FMU.

Model exchange needs the semi-discretized PDE-ODE as ``s' = F(s, u)``.  The
``Plant`` contract only has ``step``; a plant offers the continuous view by
three optional methods (duck typing):

    me_state() -> (n_s,)              current continuous state s
    me_set_state(s, u)                set s and the input u (outputs(M) follow them)
    me_derivatives(u) -> (n_s,)       F(s, u)

``bridge(plant)`` returns an object with these methods: the plant itself if it
has them, else an adapter for the known core plants (the parabolic Chebyshev
plant: s = [w, interior nodal values v]; v' = A v + B u, w' = f(w, y),
y = c_v . v + c_u u - the same matrices its ``step`` integrates exactly).
"""
from __future__ import annotations

import numpy as np

__all__ = ["bridge", "UnsupportedPlant"]


class UnsupportedPlant(TypeError):
    pass


class _ParabolicBridge:
    def __init__(self, plant):
        self.p = plant

    def me_state(self):
        return np.concatenate([self.p.w, self.p.v])

    def me_set_state(self, s, u):
        s = np.asarray(s, dtype=float)
        n_w = self.p.n_w
        self.p.w = s[:n_w].copy()
        self.p.v = s[n_w:].copy()
        self.p.u_last = float(np.ravel(u)[0])

    def me_derivatives(self, u):
        p = self.p
        u = float(np.ravel(u)[0])
        y = float(p._cy_i @ p.v + p._cy_u * u)
        dw = np.asarray(p.system.rhs(p.w, y), dtype=float)
        dv = p.A @ p.v + p.B * u
        return np.concatenate([dw, dv])


def bridge(plant):
    if all(hasattr(plant, m) for m in ("me_state", "me_set_state", "me_derivatives")):
        return plant
    try:
        from sbcontrol_core.parabolic.plant import ParabolicPlant
    except ImportError:      # pragma: no cover
        ParabolicPlant = ()
    if ParabolicPlant and isinstance(plant, ParabolicPlant):
        return _ParabolicBridge(plant)
    raise UnsupportedPlant(f"{type(plant).__name__} offers no continuous-state view "
                           "(me_state/me_set_state/me_derivatives)")
