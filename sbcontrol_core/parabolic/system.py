"""Definition of the parabolic PDE-ODE cascade (thesis (3.31), CSL paper (1)).

    w'(t)      = f(w(t), y(t))                      ODE at the unactuated boundary
                                                    (absent if n_w = 0: thesis 3.1)
    x_t(z, t)  = x_zz(z, t) + r x(z, t),  z in (0, 1)
    z = 0:  'dirichlet'  x(0, t) = 0,    y(t) = x_z(0, t)   (CSL paper)
            'neumann'    x_z(0, t) = 0,  y(t) = x(0, t)     (thesis 3.3)
    z = 1:  'dirichlet'  x(1, t) = u(t)                     (actuation)
            'neumann'    x_z(1, t) = u(t)                   (thesis Remark 3.2)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..base import SbcontrolError, as_finite_vector

__all__ = ["ParabolicSystem", "BOUNDARY_TYPES"]

BOUNDARY_TYPES = ("dirichlet", "neumann")


@dataclass(frozen=True)
class ParabolicSystem:
    """Reaction-diffusion equation with a nonlinear ODE at z = 0 (one PDE component, one
    input: ``n_x = n_u = 1``, the :class:`~sbcontrol_core.base.System` protocol).

    Parameters
    ----------
    r : float
        Reaction coefficient (1/s); any real value.
    f : callable or None
        ODE right-hand side ``f(w, y) -> (n_w,)``, w of shape (n_w,), y scalar.
        Must be analytic and written with numpy functions (it is traced by the
        Taylor engine of the controller).  None if n_w = 0.
    n_w : int
        ODE order n >= 0 (0: no ODE, y = x_z(0, t) or x(0, t) is the flat output).
    boundary0 : {'dirichlet', 'neumann'}
        Unactuated boundary condition at z = 0.
    actuation : {'dirichlet', 'neumann'}
        Type of the actuated boundary condition at z = 1.
    
    With ``n_w = 0`` (``f = None``) the system is the pure reaction-diffusion
    equation of thesis Section 3.1 / Appendix A.1.2 and y is its flat output.

    Raises
    ------
    SbcontrolError
        r not a finite number, n_w not a non-negative integer, an unknown boundary type,
        f missing for n_w > 0 or not callable.

    Examples
    --------
    >>> import numpy as np
    >>> sys = ParabolicSystem(r=2.0, f=lambda w, y: np.array([w[1], y]), n_w=2)
    >>> sys.rhs(np.array([1.0, 2.0]), 3.0)
    array([2., 3.])
    """

    r: float
    f: Callable | None
    n_w: int
    boundary0: str = "dirichlet"
    actuation: str = "dirichlet"
    n_x = n_u = 1               # one PDE component, one input (not fields)
    x_labels = ("x",)           # the System protocol's symbol of the component

    def __post_init__(self):
        try:
            r = float(self.r)
        except (TypeError, ValueError) as exc:
            raise SbcontrolError(f"reaction coefficient r must be a number, got {self.r!r}") from exc
        if not np.isfinite(r):
            raise SbcontrolError(f"reaction coefficient r must be finite, got {self.r!r}")
        object.__setattr__(self, "r", r)
        try:
            n_w_ok = int(self.n_w) == self.n_w and self.n_w >= 0
        except (TypeError, ValueError):
            n_w_ok = False
        if not n_w_ok:
            raise SbcontrolError(f"n_w must be a non-negative integer, got {self.n_w!r}")
        object.__setattr__(self, "n_w", int(self.n_w))
        for name in ("boundary0", "actuation"):
            value = str(getattr(self, name)).lower()
            if value not in BOUNDARY_TYPES:
                raise SbcontrolError(f"{name} must be one of {BOUNDARY_TYPES}, got {value!r}")
            object.__setattr__(self, name, value)
        if self.f is None:
            if self.n_w:
                raise SbcontrolError(f"f(w, y) is required for n_w = {self.n_w}")
        elif not callable(self.f):
            raise SbcontrolError("f must be callable f(w, y) (or None if n_w = 0)")

    def rhs(self, w, y):
        """Evaluate f(w, y) and check shape and finiteness.

        Parameters
        ----------
        w : (n_w,) array_like
        y : float
            Boundary value the ODE sees.

        Returns
        -------
        (n_w,) float ndarray
            Empty when n_w = 0.

        Raises
        ------
        SbcontrolError
            f raised, or returned a value of the wrong size or not finite.
        """
        if self.f is None:
            return np.zeros(0)
        try:
            value = self.f(w, y)
        except Exception as exc:  # noqa: BLE001 - report the user's error with context
            raise SbcontrolError(f"f(w, y) raised {type(exc).__name__}: {exc}") from exc
        return as_finite_vector("f(w, y)", value, self.n_w)

    @property
    def odd(self):
        """True if the flat parameterisation uses odd powers (Dirichlet at z = 0)."""
        return self.boundary0 == "dirichlet"
