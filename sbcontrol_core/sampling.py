"""One owner of time in a sampled loop: the controller's sample time and every step
derived from it.

A sampled controller has one clock, its sample time dt (the in-process loop's ``dt``, the
command line's ``--dt``, an FMU master's communication step).  Every internal step of the
controller (the predictor's dtau, the observer's step and buffer grid) and the default
resolution of the simulated plant are derived from it by :class:`Sampling`, so that
refining dt refines the whole loop.  An example marks such parameters with
``Parameter(step=...)``:

``"free"``
    Any positive value works (documented accuracy of that discretisation); left unset it is
    the sample time.  The predictor step ``dtau`` (Heun + trapezoid, O(dtau^2)) and the
    plant resolution ``plant_h`` (method of characteristics, O(h^2)).
``"multiple"``
    A positive integer multiple n dt of the sample time: the component then samples every
    n-th instant and holds (a slower sampled controller, the accuracy of a loop with
    sample time n dt); left unset it is dt.  Anything else would sample the measurements
    at instants other than the ones the component assumes (a silent time shift): rejected.
    The observer step ``observer_dt``.
``"equal"``
    Must be the sample time (left unset it is): the span ``hold_dt`` of an input
    polynomial.
"""
from __future__ import annotations

from .base import SbcontrolError, check_positive

__all__ = ["Sampling", "STEP_KINDS"]

STEP_KINDS = ("free", "multiple", "equal")


class Sampling:
    """The sample time ``dt`` (s) of a sampled loop and the internal steps it implies.

    Parameters
    ----------
    dt : float
        Controller sample time (s), > 0.

    Raises
    ------
    SbcontrolError
        ``dt`` is not finite and positive.

    Examples
    --------
    >>> s = Sampling(1e-3)
    >>> s.step("dtau", "free")             # unset: the sample time
    0.001
    >>> s.step("observer_dt", "multiple", 2e-3)
    0.002
    """

    def __init__(self, dt):
        self.dt = check_positive("dt", dt)

    def __repr__(self):
        return f"Sampling(dt={self.dt!r})"

    def multiple(self, value):
        """n with value = n dt (n >= 1), or None.

        Parameters
        ----------
        value : float
            Step (s).

        Returns
        -------
        int or None
            n >= 1 with ``|n dt - value| <= 1e-9 value``, else None.
        """
        n = int(round(float(value) / self.dt))
        if n >= 1 and abs(n * self.dt - float(value)) <= 1e-9 * float(value):
            return n
        return None

    def step(self, name, kind, value=None):
        """The internal step ``name`` of kind ``kind`` (see the module docstring): the
        sample time when ``value`` is None, else ``value`` checked against its rule.

        Parameters
        ----------
        name : str
            Parameter name, for the messages.
        kind : {"free", "multiple", "equal"}
            Rule of the step.
        value : float, optional
            Given step (s); None: unset.

        Returns
        -------
        float
            The step (s).

        Raises
        ------
        SbcontrolError
            Unknown ``kind``; ``value`` not positive; for ``"equal"`` differing from dt
            (relative 1e-12); for ``"multiple"`` no integer multiple of dt.
        """
        if kind not in STEP_KINDS:
            raise SbcontrolError(f"step kind of {name} must be one of {STEP_KINDS}, got {kind!r}")
        if value is None:
            return self.dt
        value = check_positive(name, value)
        if kind == "equal" and abs(value - self.dt) > 1e-12 * self.dt:
            raise SbcontrolError(f"{name} = {value!r} differs from the sample time dt = {self.dt!r}: "
                                 f"it spans one sample (leave {name} unset)")
        if kind == "multiple" and self.multiple(value) is None:
            raise SbcontrolError(f"{name} = {value!r} is no integer multiple of the sample time "
                                 f"dt = {self.dt!r}: it would sample at instants the loop does not "
                                 f"have (leave {name} unset, or use n * dt)")
        return value

    def apply(self, example, values, overrides=None):
        """``values`` (resolved parameters of ``example``) with every step parameter derived
        from the sample time, or, where ``overrides`` sets it, checked (raises
        :class:`SbcontrolError` with the reason).

        Parameters
        ----------
        example : Example
            Its ``parameters`` with a ``step`` kind are the step parameters.
        values : dict
            Resolved parameter values (name -> value).
        overrides : dict, optional
            Parameters the user set; a step parameter not set here is replaced by dt.

        Returns
        -------
        dict
            A copy of ``values`` with the step parameters set.

        Raises
        ------
        SbcontrolError
            A set step parameter breaks its rule (see :meth:`step`).
        """
        overrides = overrides or {}
        out = dict(values)
        for p in example.parameters:
            kind = getattr(p, "step", "")
            if not kind or p.name not in out:
                continue
            given = overrides.get(p.name)
            out[p.name] = self.step(p.name, kind, None if given is None else out[p.name])
        return out
