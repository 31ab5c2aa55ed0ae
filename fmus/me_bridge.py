"""Continuous-state view of a plant for the FMI 3.0 model-exchange FMU.

Model exchange needs the semi-discretized PDE-ODE as ``s' = F(s, u)``.  The
``Plant`` contract only has ``step``; a plant offers the continuous view by
three optional methods (duck typing):

    me_state() -> (n_s,)              current continuous state s
    me_set_state(s, u)                set s and the input u (outputs(M) follow them)
    me_derivatives(u) -> (n_s,)       F(s, u)

``bridge(plant)`` returns the plant if it has them (the parabolic Chebyshev
plant: s = [w, interior nodal values v]; v' = A v + B u, w' = f(w, y),
y = c_v . v + c_u u - the same matrices its ``step`` integrates exactly) and
raises :class:`UnsupportedPlant` otherwise.
"""
from __future__ import annotations

import numpy as np

__all__ = ["bridge", "UnsupportedPlant"]


class UnsupportedPlant(TypeError):
    pass


def bridge(plant):
    if all(hasattr(plant, m) for m in ("me_state", "me_set_state", "me_derivatives")):
        return plant
    raise UnsupportedPlant(f"{type(plant).__name__} offers no continuous-state view "
                           "(me_state/me_set_state/me_derivatives)")
