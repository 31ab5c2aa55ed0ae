"""Specialise a numba core on the user's functions (one compiled copy per f, c, kappa).

The online cores (:mod:`.predictor`, :mod:`.observer`, :mod:`.regulator`) call the user's
functions through module globals (``_F``, ``_CO``, ...).  :func:`specialise` makes a copy
of a core whose globals are bound to given functions, under a name that carries the tag
and a hash of the functions' code, so that numba's disk cache keeps one entry per
specialisation and notices when a user edits a function (numba itself watches only the
core's own file).
"""
from __future__ import annotations

import hashlib
import types

from numba import njit
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["is_jitted", "code_hash", "specialise", "compile_specialised", "borrow",
           "borrow_python"]


@intrinsic
def borrow(typingctx, arr):
    """``arr`` without its owner (a NULL meminfo), for passing a core's buffer to a user
    function: numba then skips the two atomic reference-count updates per array argument
    (measured: a third of the predictor's time at M = 400).  Compiled code only; the
    caller must keep ``arr`` itself alive while the result is used (the cores write the
    buffer again at the next node).

    Parameters
    ----------
    arr : array
        In compiled code.

    Returns
    -------
    array
        The same data, shape and strides.
    """
    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        out = context.make_array(sig.return_type)(context, builder)
        for name in ("nitems", "itemsize", "data", "shape", "strides"):
            setattr(out, name, getattr(src, name))
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        return out._getvalue()
    return arr(arr), codegen


def borrow_python(arr):
    """:func:`borrow` of a plain-Python copy of a core (an intrinsic runs only compiled).

    Parameters
    ----------
    arr : ndarray

    Returns
    -------
    ndarray
        ``arr`` itself.
    """
    return arr


def is_jitted(fn):
    """Whether ``fn`` is a numba CPU dispatcher (an ``@njit`` function).

    Parameters
    ----------
    fn : object

    Returns
    -------
    bool
    """
    from numba.core.registry import CPUDispatcher
    return isinstance(fn, CPUDispatcher)


def code_hash(fns):
    """A hash of the code of ``fns`` and of what they reach through their globals.

    Parameters
    ----------
    fns : sequence of callables
        Plain or jitted functions.

    Returns
    -------
    str
        10 hex digits over the byte code, constants and names of ``fns`` and of the
        jitted functions (and numeric constants) their globals name.
    """
    h = hashlib.sha1()
    seen = set()

    def visit(fn):
        py = getattr(fn, "py_func", fn)
        code = getattr(py, "__code__", None)
        if code is None or id(code) in seen:
            return
        seen.add(id(code))
        h.update(code.co_code)
        h.update(repr(code.co_consts).encode())
        h.update(repr(code.co_names).encode())
        glob = getattr(py, "__globals__", {})
        for nm in code.co_names:
            obj = glob.get(nm)
            if is_jitted(obj):
                visit(obj)
            elif isinstance(obj, (tuple, float, int)):
                h.update(repr(obj).encode())
    for fn in fns:
        visit(fn)
    return h.hexdigest()[:10]


def specialise(core, prefix, tag, bound, hashed=None):
    """A plain-Python copy of ``core`` with the globals ``bound`` (name -> function).

    Parameters
    ----------
    core : function
    prefix : str
        Start of the copy's name (numba's cache index is keyed by it).
    tag : str or None
        Unique name (e.g. the example's); with it the name also carries
        :func:`code_hash` of ``hashed`` (default: the bound functions).
    bound : dict
    hashed : sequence of functions, optional

    Returns
    -------
    function
        The copy, named ``prefix_tag_hash`` (``prefix_anon`` without a tag).
    """
    name = prefix + "_" + ("".join(ch if ch.isalnum() else "_" for ch in tag) if tag else "anon")
    if tag:
        name += "_" + code_hash(tuple(bound.values()) if hashed is None else hashed)
    g = dict(core.__globals__)
    g.update(bound)
    code = core.__code__.replace(co_name=name, co_qualname=name)
    return types.FunctionType(code, g, name)


def compile_specialised(core, prefix, tag, bound, python_bound=None):
    """:func:`specialise`, compiled by numba when every bound function is jitted.

    Parameters
    ----------
    core, prefix, tag, bound
        As :func:`specialise`.
    python_bound : dict, optional
        More globals of the plain-Python copy only (e.g. a Python stand-in for a numba
        intrinsic the core calls).

    Returns
    -------
    callable
        The numba dispatcher (disk-cached when ``tag`` is given), or the plain-Python copy
        when a bound function is not jitted.
    """
    if all(is_jitted(h) for h in bound.values()):
        return njit(cache=tag is not None)(specialise(core, prefix, tag, bound))
    return specialise(core, prefix, tag, {**bound, **(python_bound or {})},
                      hashed=tuple(bound.values()))
