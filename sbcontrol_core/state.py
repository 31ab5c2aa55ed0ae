"""Checks of a state to be restored against the object that receives it.

A state restored with ``set_state`` may come from anywhere (an FMU state deserialized
from bytes a host read from disk): before anything of the receiving object changes,
:func:`check_object_state` compares it with the object's own state layout -- the
*template*, ``obj.state_template(state)`` where the class defines it, else
``obj.get_state()`` -- and raises :class:`~sbcontrol_core.base.SbcontrolError` naming
the first mismatch.  Rules (template value -> what the state must hold there):

- dict: a dict with exactly the same keys (unknown and missing keys rejected);
- numpy array: an array of the same dtype and exactly the same shape;
- tuple / list: the same kind of sequence, same length, item by item;
- bool: a bool; int: an int (not a bool) >= 0 unless the template is negative;
- float: a finite real number (an int is accepted) unless the template is not finite;
- str: a str; None: None;
- :class:`Optional` (x): None or a value matching x;
- :class:`Range` (x, lo, hi): a value matching x with lo <= value <= hi;
- a callable: called as ``check(value, where)`` (raises on a bad value).

No FMI import here (layering rule): the FMU binding and the core objects call it.
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from .base import SbcontrolError

__all__ = ["Optional", "Range", "check_state", "check_object_state", "is_dict", "state_template"]


class Optional:
    """Template of a value that may also be None (e.g. a time before the first sample).

    Parameters
    ----------
    template : object
        Template the value must match when it is not None.
    """

    def __init__(self, template):
        self.template = template


class Range:
    """Template of a scalar that must also lie in [lo, hi] (the limits the object's own
    step methods enforce, e.g. a plant's sub-step).

    Parameters
    ----------
    template : int or float
        Template the value must match first.
    lo, hi : float
        Inclusive limits.
    """

    def __init__(self, template, lo, hi):
        self.template, self.lo, self.hi = template, lo, hi


def is_dict(value, where):
    """Template callable: any dict (its content checked elsewhere, e.g. by the object
    it is restored into).

    Parameters
    ----------
    value : object
        Value found in the state.
    where : str
        Its location, for the message.

    Raises
    ------
    SbcontrolError
        ``value`` is not a dict.
    """
    if not isinstance(value, dict):
        _fail(where, f"must be a dict, got {type(value).__name__}")


def _fail(where, what):
    raise SbcontrolError(f"state rejected: {where} {what}")


def _is_real(v):
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def check_state(state, template, where="state"):
    """Raise SbcontrolError unless ``state`` has the layout of ``template`` (rules above).

    Parameters
    ----------
    state : object
        State to be restored.
    template : object
        Layout it must have (see the module docstring).
    where : str
        Location of ``state``, the start of the message (nested keys and indices are
        appended, e.g. ``state['x'][0]``).

    Raises
    ------
    SbcontrolError
        The first mismatch, or a template of an unsupported type.

    Examples
    --------
    >>> check_state({"t": 0.5, "k": 3}, {"t": 0.0, "k": Range(0, 0, 10)})
    >>> check_state({"t": 0.5}, {"t": 0.0, "k": 0})
    Traceback (most recent call last):
    ...
    sbcontrol_core.base.SbcontrolError: state rejected: state lacks the keys ['k']
    """
    if isinstance(template, Optional):
        if state is not None:
            check_state(state, template.template, where)
        return
    if isinstance(template, Range):
        check_state(state, template.template, where)
        if not (template.lo <= state <= template.hi):
            _fail(where, f"= {state!r} is outside [{template.lo!r}, {template.hi!r}]")
        return
    if isinstance(template, dict):
        if not isinstance(state, dict):
            _fail(where, f"must be a dict, got {type(state).__name__}")
        unknown = sorted(map(str, set(state) - set(template)))
        missing = sorted(map(str, set(template) - set(state)))
        if unknown:
            _fail(where, f"has unknown keys {unknown[:5]}")
        if missing:
            _fail(where, f"lacks the keys {missing[:5]}")
        for k, t in template.items():
            check_state(state[k], t, f"{where}[{k!r}]")
        return
    if isinstance(template, np.ndarray):
        if not isinstance(state, np.ndarray):
            _fail(where, f"must be an array, got {type(state).__name__}")
        if state.dtype != template.dtype or state.shape != template.shape:
            _fail(where, f"must be a {template.dtype} array of shape {template.shape}, got "
                  f"{state.dtype} {state.shape}")
        return
    if isinstance(template, (tuple, list)):
        if type(state) is not type(template) or len(state) != len(template):
            _fail(where, f"must be a {type(template).__name__} of {len(template)} items")
        for i, (s, t) in enumerate(zip(state, template)):
            check_state(s, t, f"{where}[{i}]")
        return
    if isinstance(template, (bool, np.bool_)):
        if not isinstance(state, (bool, np.bool_)):
            _fail(where, f"must be a bool, got {type(state).__name__}")
        return
    if isinstance(template, numbers.Integral):
        if not isinstance(state, numbers.Integral) or isinstance(state, (bool, np.bool_)):
            _fail(where, f"must be an int, got {type(state).__name__}")
        if template >= 0 and state < 0:
            _fail(where, f"= {state} must be >= 0")
        return
    if isinstance(template, numbers.Real):
        if not _is_real(state):
            _fail(where, f"must be a number, got {type(state).__name__}")
        if math.isfinite(template) and not math.isfinite(state):
            _fail(where, f"= {state!r} is not finite")
        return
    if isinstance(template, str):
        if not isinstance(state, str):
            _fail(where, f"must be a str, got {type(state).__name__}")
        return
    if template is None:
        if state is not None:
            _fail(where, f"must be None, got {type(state).__name__}")
        return
    if callable(template):
        template(state, where)
        return
    raise SbcontrolError(f"state template at {where}: unsupported {type(template).__name__}")


def state_template(obj, state=None):
    """The template of ``obj``'s states: ``obj.state_template(state)`` if the class
    defines it (layouts that depend on the state, e.g. a plant's sub-step grid), else
    ``obj.get_state()``.

    Parameters
    ----------
    obj : object
        Object with ``get_state()``.
    state : dict, optional
        The state to be checked (passed to ``obj.state_template``).

    Returns
    -------
    object
        The template, for :func:`check_state`.
    """
    own = getattr(obj, "state_template", None)
    return own(state) if own is not None else obj.get_state()


def check_object_state(obj, state, where=None):
    """Raise SbcontrolError unless ``state`` can be restored into ``obj`` (nothing changed).

    Parameters
    ----------
    obj : object
        Receiving object (see :func:`state_template`).
    state : object
        State to be restored.
    where : str, optional
        Start of the message (default: the class name of ``obj``).

    Raises
    ------
    SbcontrolError
        ``state`` does not match the template of ``obj``.
    """
    check_state(state, state_template(obj, state), where or type(obj).__name__)
