"""Interpolation in the uniform characteristic tables of :class:`~.system.HyperbolicSystem`
(compiled; shared by the kernel solvers (2.10) and (38)).

The system tabulates phi_k(z) (travel time from z to the boundary) and its inverse psi_k
with their derivatives on uniform grids; these helpers evaluate the tables by cubic
Hermite (values and slopes) or linear interpolation, clamped to the table.
"""
from __future__ import annotations

from numba import njit

__all__ = ["cell", "herm", "lin", "phi_at", "psi_at"]


@njit(cache=True, inline="always")
def cell(s, T):
    """Cell of a position in a table of T uniform nodes (clamped to the table).

    Parameters
    ----------
    s : float
        Position in node units (0 .. T - 1).
    T : int
        Number of nodes (>= 2).

    Returns
    -------
    k : int
        Cell index, 0 .. T - 2.
    t : float
        Local coordinate in [0, 1].
    """
    if s < 0.0:
        s = 0.0
    if s > T - 1.0:
        s = T - 1.0
    k = int(s)
    if k > T - 2:
        k = T - 2
    return k, s - k


@njit(cache=True)
def herm(ytab, dtab, x0, hx, x):
    """Cubic Hermite interpolation of a table of values and slopes.

    Parameters
    ----------
    ytab, dtab : (T,) arrays
        Values and derivatives at the nodes x0 + j hx.
    x0, hx : float
        First node and spacing.
    x : float
        Where to evaluate (clamped to the table).

    Returns
    -------
    float
    """
    k, t = cell((x - x0) / hx, ytab.shape[0])
    h00 = (1 + 2 * t) * (1 - t) ** 2
    h10 = t * (1 - t) ** 2
    h01 = t * t * (3 - 2 * t)
    h11 = t * t * (t - 1)
    return h00 * ytab[k] + h10 * hx * dtab[k] + h01 * ytab[k + 1] + h11 * hx * dtab[k + 1]


@njit(cache=True)
def lin(tab, x):
    """Linear interpolation in a uniform table on [0, 1].

    Parameters
    ----------
    tab : (T,) array
        Values at j / (T - 1).
    x : float
        Where to evaluate (clamped to [0, 1]).

    Returns
    -------
    float
    """
    k, t = cell(x * (tab.shape[0] - 1), tab.shape[0])
    return (1.0 - t) * tab[k] + t * tab[k + 1]


@njit(cache=True)
def phi_at(k, z, ph, dph, hz):
    """phi_k(z) from the system's tables (``phi_tab``, ``dphi_tab``, ``hz_tab``).

    Parameters
    ----------
    k : int
        Component.
    z : float
        Position in [0, 1].
    ph, dph : (n, T) arrays
        Tabulated phi_k and its derivative on z = j hz.
    hz : float
        Table spacing.

    Returns
    -------
    float
    """
    return herm(ph[k], dph[k], 0.0, hz, z)


@njit(cache=True)
def psi_at(k, s, ps, dps, s0, hs):
    """psi_k(s), the inverse of phi_k, from the system's tables.

    Parameters
    ----------
    k : int
        Component.
    s : float
        Travel time.
    ps, dps : (n, T) arrays
        Tabulated psi_k and its derivative on s = s0[k] + j hs[k].
    s0, hs : (n,) arrays
        First node and spacing per component.

    Returns
    -------
    float
    """
    return herm(ps[k], dps[k], s0[k], hs[k], s)
