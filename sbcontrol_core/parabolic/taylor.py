"""Truncated power-series (Taylor-mode) arithmetic over user-supplied ODEs.

The solution-based controllers need the time derivatives of κ(t, w(t)) along the
ODE w' = f(w, y(t)) up to a high order N (thesis (3.44), CSL paper (18)), where
the boundary signal y(t) has known Taylor coefficients (the flat coordinates).
Time is traced as one more variable with t' = 1, so a time-varying κ (tracking:
references, their derivatives) gets its time derivatives from the same arithmetic;
a reference that is not an elementary expression (the Gevrey step, an integral)
enters as a :class:`Signal` that supplies its own Taylor coefficients.
Symbolic Lie derivatives are far too slow (~45 s for order 6 on the CSL
example), so the derivatives are computed *exactly* (to round-off) by Taylor
arithmetic:

1. ``trace`` evaluates the user's plain Python functions f(w, y) and κ(t, w) once
   on symbolic placeholders and records a tape of elementary operations
   (+, -, *, /, powers, exp, log, log1p, sin, cos, tan, sinh, cosh, tanh,
   arctan, sqrt).  Users write ordinary code with numpy functions
   (``np.sin(w[0])``); no derivative is ever hand-written.
2. ``taylor_kernel`` (numba) runs the classical Taylor method on that tape:
   at order j it computes the j-th coefficient of every tape entry from the
   lower ones (Cauchy products and the standard recurrences for elementary
   functions) and gets w_{j+1} = [f]_j / (j + 1).  Cost O(N^2 * tape length).

The result is the Taylor coefficients c_j of κ(t0 + s, w(t0 + s)) = Σ c_j s^j, so
the j-th time derivative is j! c_j.
"""
from __future__ import annotations

import math
import numbers

import numpy as np
from numba import njit

from ..base import SbcontrolError

__all__ = ["Tape", "Signal", "trace", "taylor_coefficients", "TaylorODE"]

# opcodes ------------------------------------------------------------------
OP_ADD, OP_SUB, OP_MUL, OP_DIV = 0, 1, 2, 3
OP_ADDC, OP_MULC, OP_RSUBC, OP_RDIVC = 4, 5, 6, 7       # a + c, a * c, c - a, c / a
OP_EXP, OP_LOG, OP_LOG1P, OP_POWC = 8, 9, 10, 11
OP_SIN, OP_COS, OP_SINH, OP_COSH = 12, 13, 14, 15        # write (out, aux) pair
OP_TANH, OP_ARCTAN, OP_TAN, OP_NEG = 16, 17, 18, 19
OP_SIGNAL = 21                                           # external signal of t


class _Node:
    """Placeholder recorded while tracing a user function."""

    __slots__ = ("tape", "slot")
    __array_priority__ = 1000

    def __init__(self, tape, slot):
        self.tape = tape
        self.slot = slot

    # arithmetic -----------------------------------------------------------
    def _bin(self, other, op, opc, reverse_opc=None):
        if isinstance(other, _Node):
            return self.tape.emit(op, self, other)
        if isinstance(other, numbers.Real) or (isinstance(other, np.ndarray) and other.ndim == 0):
            return self.tape.emit(opc, self, None, float(other))
        return NotImplemented

    def __add__(self, o):
        return self._bin(o, OP_ADD, OP_ADDC)

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, numbers.Real):
            return self.tape.emit(OP_ADDC, self, None, -float(o))
        return self._bin(o, OP_SUB, None)

    def __rsub__(self, o):
        if isinstance(o, numbers.Real):
            return self.tape.emit(OP_RSUBC, self, None, float(o))
        return NotImplemented

    def __mul__(self, o):
        return self._bin(o, OP_MUL, OP_MULC)

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, numbers.Real):
            return self.tape.emit(OP_MULC, self, None, 1.0 / float(o))
        return self._bin(o, OP_DIV, None)

    def __rtruediv__(self, o):
        if isinstance(o, numbers.Real):
            return self.tape.emit(OP_RDIVC, self, None, float(o))
        return NotImplemented

    def __neg__(self):
        return self.tape.emit(OP_NEG, self)

    def __pos__(self):
        return self

    def __pow__(self, p):
        if isinstance(p, _Node):
            return np.exp(p * np.log(self))
        p = float(p)
        if p == round(p) and 0 <= p <= 64:
            return _int_power(self, int(p))
        return self.tape.emit(OP_POWC, self, None, p)

    def __rpow__(self, base):
        return np.exp(self * math.log(float(base)))

    # things an analytic f must not do ---------------------------------------
    def _no_branch(self, *args):
        raise SbcontrolError(
            "f and kappa must be analytic expressions of their arguments: comparisons, "
            "branches, abs/min/max or float() on the state cannot be differentiated by "
            "Taylor arithmetic")

    __lt__ = __le__ = __gt__ = __ge__ = __bool__ = __float__ = __abs__ = _no_branch

    # numpy ufuncs ---------------------------------------------------------
    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            return NotImplemented
        if any(isinstance(v, np.ndarray) and v.ndim > 0 for v in inputs):
            # arrays of numbers/nodes: object loops call the Python operators and
            # the same-named methods below element by element
            return ufunc(*[_as_object_array(v) for v in inputs])
        args = [float(v) if isinstance(v, (np.generic, np.ndarray)) else v for v in inputs]
        if ufunc in _BINARY and len(args) == 2:
            return _BINARY[ufunc](*args)
        handler = _UNARY.get(ufunc)
        if handler is None or len(args) != 1:
            raise SbcontrolError(f"numpy function {ufunc.__name__} is not supported in f or kappa")
        return handler(args[0])

    def sqrt(self):
        return self ** 0.5


# method forms used by numpy's object-dtype loops (np.sin(array_of_nodes) calls .sin())
for _name, _op in (("exp", OP_EXP), ("log", OP_LOG), ("log1p", OP_LOG1P), ("sin", OP_SIN),
                   ("cos", OP_COS), ("sinh", OP_SINH), ("cosh", OP_COSH), ("tanh", OP_TANH),
                   ("arctan", OP_ARCTAN), ("tan", OP_TAN)):
    setattr(_Node, _name, lambda self, _op=_op: self.tape.emit(_op, self))


def _as_object_array(v):
    if isinstance(v, np.ndarray):
        return v.astype(object)
    arr = np.empty((), dtype=object)    # wrap a node: no __array_ufunc__ recursion
    arr[()] = v
    return arr


def _int_power(node, p):
    if p == 0:
        return 1.0
    result, base = None, node
    while p:
        if p & 1:
            result = base if result is None else result * base
        p >>= 1
        if p:
            base = base * base
    return result


def _unary(op):
    def apply(a):
        if isinstance(a, _Node):
            return a.tape.emit(op, a)
        raise TypeError
    return apply


_UNARY = {
    np.exp: _unary(OP_EXP), np.log: _unary(OP_LOG), np.log1p: _unary(OP_LOG1P),
    np.sin: _unary(OP_SIN), np.cos: _unary(OP_COS), np.sinh: _unary(OP_SINH),
    np.cosh: _unary(OP_COSH), np.tanh: _unary(OP_TANH), np.arctan: _unary(OP_ARCTAN),
    np.tan: _unary(OP_TAN), np.negative: _unary(OP_NEG), np.positive: lambda a: a,
    np.sqrt: lambda a: a ** 0.5, np.square: lambda a: a * a,
    np.expm1: lambda a: np.exp(a) - 1.0, np.reciprocal: lambda a: 1.0 / a,
    np.cbrt: lambda a: a ** (1.0 / 3.0),
}
_BINARY = {
    np.add: lambda a, b: a + b, np.subtract: lambda a, b: a - b,
    np.multiply: lambda a, b: a * b, np.divide: lambda a, b: a / b,
    np.true_divide: lambda a, b: a / b, np.power: lambda a, b: a ** b,
}


class Tape:
    """A recorded sequence of elementary operations over numbered slots.

    Slots 0..n_w-1 hold w, slot n_w holds y, slot n_w + 1 holds t; every
    operation writes one slot (sin/cos-like pairs also an auxiliary slot).
    ``signals`` are the :class:`Signal` objects read by OP_SIGNAL entries (the
    entry's constant is the index into this list).

    Parameters
    ----------
    n_w : int
        ODE order (number of w slots).
    """

    def __init__(self, n_w):
        self.n_w = n_w
        self.t_slot = n_w + 1
        self.n_slots = n_w + 2
        self.ops = []          # (op, a, b, out, aux, const)
        self._seen = {}        # (op, a, b, const) -> node: common subexpressions once
        self.signals = []

    def emit_signal(self, signal, t):
        """Slot holding ``signal(t)``; ``t`` must be the traced time itself.

        Parameters
        ----------
        signal : Signal
        t : traced node
            The time slot of this tape.

        Returns
        -------
        traced node
            The node of ``signal(t)``.

        Raises
        ------
        SbcontrolError
            ``t`` is not this tape's time itself (an expression of t or of the state).
        """
        if not (isinstance(t, _Node) and t.tape is self and t.slot == self.t_slot):
            raise SbcontrolError(
                f"{type(signal).__name__} must be called with the time t itself (got an "
                "expression of t or of the state); write e.g. y_r(t) and transform its value")
        for i, s in enumerate(self.signals):
            if s is signal:
                return self.emit(OP_SIGNAL, t, None, float(i))
        self.signals.append(signal)
        return self.emit(OP_SIGNAL, t, None, float(len(self.signals) - 1))

    def emit(self, op, a, b=None, const=0.0):
        """Record ``out = op(a, b, const)`` once (a repeated operation returns its node).

        Parameters
        ----------
        op : int
            Opcode (``OP_*`` of this module).
        a, b : traced node
            Operands (``b`` None for unary operations).
        const : float
            Constant operand (e.g. of OP_MULC, OP_ADDC, an index for OP_SIGNAL).

        Returns
        -------
        traced node
            The node of the result.
        """
        key = (op, a.slot, -1 if b is None else b.slot, const)
        if op in (OP_ADD, OP_MUL) and key[2] < key[1]:
            key = (op, key[2], key[1], const)       # commutative: one canonical order
        node = self._seen.get(key)
        if node is not None:
            return node
        out = self.n_slots
        aux = -1
        self.n_slots += 1
        if op in (OP_SIN, OP_COS, OP_SINH, OP_COSH, OP_TANH, OP_ARCTAN, OP_TAN):
            aux = self.n_slots
            self.n_slots += 1
        self.ops.append((op, a.slot, -1 if b is None else b.slot, out, aux, const))
        node = self._seen[key] = _Node(self, out)
        return node

    def slot_of(self, value, name):
        """Slot of a traced output; constants get a slot of their own.

        Parameters
        ----------
        value : traced node or float
        name : str
            Function that returned ``value`` (``"f"``, ``"kappa"``), for the messages.

        Returns
        -------
        int

        Raises
        ------
        SbcontrolError
            ``value`` is neither a traced node nor a finite number.
        """
        if isinstance(value, _Node):
            return value.slot
        try:
            c = float(value)
        except (TypeError, ValueError) as exc:
            raise SbcontrolError(f"{name} returned a non-numeric entry {value!r}") from exc
        if not math.isfinite(c):
            raise SbcontrolError(f"{name} returned a non-finite constant {c}")
        base = _Node(self, self.n_w)  # any node: OP_MULC by 0 then ADDC c
        zero = self.emit(OP_MULC, base, None, 0.0)
        return self.emit(OP_ADDC, zero, None, c).slot

    def arrays(self):
        """The tape as arrays for the compiled recurrence.

        Returns
        -------
        code : (n_ops, 5) int64 ndarray
            Opcode, a, b, out, aux per operation (a missing operand is 0).
        constants : (n_ops,) float ndarray
        """
        code = np.array([o[:5] for o in self.ops], dtype=np.int64).reshape(-1, 5)
        # a missing second operand points at slot 0 (never read)
        code[code < 0] = 0
        cs = np.array([o[5] for o in self.ops], dtype=float)
        return code, cs


def trace(f, kappa, n_w):
    """Record ``f(w, y)`` (R^n x R -> R^n) and ``kappa(t, w)`` (R x R^n -> R) on a tape.

    ``f`` may be None if n_w = 0 (no ODE: κ(t) is then a reference of the flat output).

    Parameters
    ----------
    f : callable or None
        ``f(w, y) -> (n_w,)`` written with numpy functions (traced, not evaluated).
    kappa : callable
        ``kappa(t, w) -> scalar``.
    n_w : int

    Raises
    ------
    SbcontrolError
        ``f`` missing for n_w > 0, ``f`` or ``kappa`` raising while traced, returning
        the wrong number of values or a non-finite constant.

    Returns
    -------
    tape : Tape
    f_slots : (n_w,) int array, slots of the components of f
    kappa_slot : int
    """
    tape = Tape(n_w)
    w = np.empty(n_w, dtype=object)
    for i in range(n_w):
        w[i] = _Node(tape, i)
    y = _Node(tape, n_w)
    t = _Node(tape, tape.t_slot)
    if f is None:
        if n_w:
            raise SbcontrolError("f(w, y) is required when n_w > 0")
        fw = np.zeros(0, dtype=object)
    else:
        try:
            fw = f(w, y)
        except SbcontrolError:
            raise
        except Exception as exc:  # noqa: BLE001 - report the user's own error clearly
            raise SbcontrolError(f"tracing f(w, y) failed: {type(exc).__name__}: {exc}") from exc
    fw = np.asarray(fw, dtype=object).ravel()
    if fw.shape != (n_w,):
        raise SbcontrolError(f"f(w, y) must return {n_w} values, got shape {fw.shape}")
    f_slots = np.array([tape.slot_of(v, "f") for v in fw], dtype=np.int64)
    try:
        kw = kappa(t, w)
    except SbcontrolError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise SbcontrolError(f"tracing kappa(t, w) failed: {type(exc).__name__}: {exc}") from exc
    kw = np.asarray(kw, dtype=object).ravel()
    if kw.shape != (1,):
        raise SbcontrolError(f"kappa(t, w) must return one value, got shape {kw.shape}")
    kappa_slot = tape.slot_of(kw[0], "kappa")
    return tape, f_slots, int(kappa_slot)


@njit(cache=True, inline="always", error_model="numpy")
def _conv(S, a, b, j):
    """Coefficient j of the product of rows a and b."""
    s = 0.0
    for i in range(j + 1):
        s += S[a, i] * S[b, j - i]
    return s


@njit(cache=True, inline="always", error_model="numpy")
def _dconv(S, a, b, j):
    """(1/j) Σ_{i=1..j} i a_i b_{j-i}: coefficient j of the antiderivative of a' b."""
    s = 0.0
    for i in range(1, j + 1):
        s += i * S[a, i] * S[b, j - i]
    return s / j


def _taylor_recurrence(code, cs, n_w, w0, ycoef, N, f_slots, kappa_slot, S, t0, sig, c):
    """Taylor coefficients c[0..N] of κ(t0 + s, w(t0 + s)) for w' = f(w, y), w(t0) = w0.

    ``code`` (n_ops, 5) holds (opcode, a, b, out, aux) per tape entry, ``cs`` the
    constants; ycoef[j] is the j-th Taylor coefficient of y (zero beyond its
    length); sig (n_signals, N + 1) the Taylor coefficients of the signals at t0;
    S (n_slots, N + 1) is workspace; c (>= N + 1,) receives the result.  Plain
    Python: compiled as :func:`taylor_kernel` (summation in program order) and
    inlined into the controller's one compiled call (``parabolic.controller``,
    reassociated sums).
    """
    ny = ycoef.shape[0]
    for i in range(n_w):
        S[i, 0] = w0[i]
    n_ops = code.shape[0]
    for j in range(N + 1):
        S[n_w, j] = ycoef[j] if j < ny else 0.0
        S[n_w + 1, j] = t0 if j == 0 else (1.0 if j == 1 else 0.0)     # t' = 1
        for k in range(n_ops):
            op = code[k, 0]
            a = code[k, 1]
            b = code[k, 2]
            o = code[k, 3]
            x = code[k, 4]
            if op == 0:
                S[o, j] = S[a, j] + S[b, j]
            elif op == 1:
                S[o, j] = S[a, j] - S[b, j]
            elif op == 2:
                S[o, j] = _conv(S, a, b, j)
            elif op == 3:  # a / b
                s = S[a, j]
                for i in range(1, j + 1):
                    s -= S[b, i] * S[o, j - i]
                S[o, j] = s / S[b, 0]
            elif op == 4:
                S[o, j] = S[a, j] + cs[k] if j == 0 else S[a, j]
            elif op == 5:
                S[o, j] = S[a, j] * cs[k]
            elif op == 6:
                S[o, j] = cs[k] - S[a, j] if j == 0 else -S[a, j]
            elif op == 7:  # c / a
                if j == 0:
                    S[o, 0] = cs[k] / S[a, 0]
                else:
                    s = 0.0
                    for i in range(1, j + 1):
                        s -= S[a, i] * S[o, j - i]
                    S[o, j] = s / S[a, 0]
            elif op == 8:  # exp
                S[o, j] = math.exp(S[a, 0]) if j == 0 else _dconv(S, a, o, j)
            elif op == 9 or op == 10:  # log, log1p: o' = a' / a
                if j == 0:
                    S[o, 0] = math.log(S[a, 0]) if op == 9 else math.log1p(S[a, 0])
                else:
                    a0 = S[a, 0] + (1.0 if op == 10 else 0.0)
                    s = j * S[a, j]
                    for i in range(1, j):
                        s -= i * S[o, i] * S[a, j - i]
                    S[o, j] = s / (j * a0)
            elif op == 11:  # a ** p
                p = cs[k]
                if j == 0:
                    S[o, 0] = S[a, 0] ** p
                else:
                    s = 0.0
                    for i in range(1, j + 1):
                        s += ((p + 1.0) * i - j) * S[a, i] * S[o, j - i]
                    S[o, j] = s / (j * S[a, 0])
            elif op >= 12 and op <= 15:
                # sin/cos (12, 13) and sinh/cosh (14, 15) pairs: (sn, cs) = the slots
                # holding sin(h) and cos(h); sn' = a' cs, cs' = sg a' sn
                sn, cs_ = (o, x) if op == 12 or op == 14 else (x, o)
                sg = -1.0 if op <= 13 else 1.0
                if j == 0:
                    if op <= 13:
                        S[sn, 0] = math.sin(S[a, 0])
                        S[cs_, 0] = math.cos(S[a, 0])
                    else:
                        S[sn, 0] = math.sinh(S[a, 0])
                        S[cs_, 0] = math.cosh(S[a, 0])
                else:
                    S[sn, j] = _dconv(S, a, cs_, j)
                    S[cs_, j] = sg * _dconv(S, a, sn, j)
            elif op == 16 or op == 18:  # tanh (x = 1 - o^2), tan (x = 1 + o^2)
                sg = -1.0 if op == 16 else 1.0
                if j == 0:
                    S[o, 0] = math.tanh(S[a, 0]) if op == 16 else math.tan(S[a, 0])
                    S[x, 0] = 1.0 + sg * S[o, 0] * S[o, 0]
                else:
                    S[o, j] = _dconv(S, a, x, j)
                    S[x, j] = sg * _conv(S, o, o, j)
            elif op == 17:  # arctan: o' = a' / x, x = 1 + a^2
                S[x, j] = (1.0 if j == 0 else 0.0) + _conv(S, a, a, j)
                if j == 0:
                    S[o, 0] = math.atan(S[a, 0])
                else:
                    s = j * S[a, j]
                    for i in range(1, j):
                        s -= i * S[o, i] * S[x, j - i]
                    S[o, j] = s / (j * S[x, 0])
            elif op == 19:
                S[o, j] = -S[a, j]
            elif op == 21:
                S[o, j] = sig[int(cs[k]), j]
            else:
                S[o, j] = S[a, j]
        c[j] = S[kappa_slot, j]
        if j < N:
            for i in range(n_w):
                S[i, j + 1] = S[f_slots[i], j] / (j + 1)
    return c


taylor_recurrence = njit(inline="always", error_model="numpy")(_taylor_recurrence)


@njit(cache=True, error_model="numpy")
def taylor_kernel(code, cs, n_w, w0, ycoef, N, f_slots, kappa_slot, S, t0, sig):
    """:func:`_taylor_recurrence` compiled with the sums in program order; returns c[0..N]."""
    return taylor_recurrence(code, cs, n_w, w0, ycoef, N, f_slots, kappa_slot, S, t0, sig,
                             np.empty(N + 1))


class Signal:
    """A known function of time r(t) that supplies its own Taylor coefficients.

    Subclasses implement :meth:`taylor`; calling the signal on a float gives its
    value, calling it on the traced time ``t`` inside ``kappa(t, w)`` records it on
    the tape (only t itself, not an expression of t, may be passed).
    """

    def taylor(self, t, order):
        """(order + 1,) Taylor coefficients r_j of r(t + s) = Σ r_j s^j.

        Parameters
        ----------
        t : float
            Expansion point (s).
        order : int
            Highest coefficient.

        Returns
        -------
        (order + 1,) float ndarray
        """
        raise NotImplementedError

    def __call__(self, t):
        if isinstance(t, _Node):
            return t.tape.emit_signal(self, t)
        if isinstance(t, np.ndarray) and t.ndim > 0:
            return np.array([self.taylor(float(tt), 0)[0] for tt in t.ravel()]).reshape(t.shape)
        return float(self.taylor(float(t), 0)[0])

    def derivative(self, m=1):
        """The signal d^m r / dt^m (a :class:`Signal` too).

        Parameters
        ----------
        m : int
            Derivative order, >= 0 (0: the signal itself).

        Returns
        -------
        Signal

        Raises
        ------
        SbcontrolError
            m < 0.
        """
        return _DerivedSignal(self, int(m)) if m else self


class _DerivedSignal(Signal):
    def __init__(self, parent, m):
        if m < 0:
            raise SbcontrolError(f"derivative order must be >= 0, got {m}")
        self.parent, self.m = parent, m
        self._fall = {}

    def taylor(self, t, order):
        c = self.parent.taylor(t, order + self.m)
        fall = self._fall.get(order)
        if fall is None:         # once per order: the controller asks at every sample
            # coefficient j of r^(m)(t + s) is (j + m)! / j! r_{j+m}
            fall = self._fall[order] = np.exp(np.array(
                [math.lgamma(jj + self.m + 1) - math.lgamma(jj + 1) for jj in range(order + 1)]))
        return fall * c[self.m:]


class TaylorODE:
    """Taylor coefficients of κ(t0 + s, w(t0 + s)) along w' = f(w, y) for given y-series.

    Parameters
    ----------
    f : callable f(w, y) -> (n_w,), or None if n_w = 0
    kappa : callable kappa(t, w) -> scalar
    n_w : int
    order : int
        Highest coefficient N computed.

    Raises
    ------
    SbcontrolError
        ``order`` not a non-negative integer, or tracing failed (see :func:`trace`).
    """

    def __init__(self, f, kappa, n_w, order):
        if int(order) != order or order < 0:
            raise SbcontrolError(f"order must be a non-negative integer, got {order!r}")
        self.order = int(order)
        self.n_w = int(n_w)
        self.tape, self.f_slots, self.kappa_slot = trace(f, kappa, self.n_w)
        self.signals = tuple(self.tape.signals)
        self._arrays = self.tape.arrays()
        self._work = np.zeros((self.tape.n_slots, self.order + 1))
        self._sig = np.zeros((len(self.signals), self.order + 1))
        # compile / load the numba kernel now, not inside the first control step
        self.coefficients(np.zeros(self.n_w), np.zeros(1))

    def coefficients(self, w, ycoef, t=0.0):
        """c[0..N] with κ(t + s, w(t + s)) = Σ c_j s^j; ``ycoef`` Taylor coefficients of y.

        ``w`` and ``ycoef`` must be float64 arrays (every entry of the workspace
        read at order j is written before, so it is not cleared).

        Parameters
        ----------
        w : (n_w,) float64 ndarray
            ODE state at t.
        ycoef : (n_y,) float64 ndarray
            Taylor coefficients y_0, y_1, .. of y(t + s); those beyond n_y are zero.
        t : float
            Expansion time (s), read by the traced signals.

        Returns
        -------
        (N + 1,) float ndarray
        """
        code, cs = self._arrays
        for i, signal in enumerate(self.signals):
            self._sig[i] = signal.taylor(float(t), self.order)
        return taylor_kernel(code, cs, self.n_w, w, ycoef, self.order, self.f_slots,
                             self.kappa_slot, self._work, float(t), self._sig)


def taylor_coefficients(f, kappa, w, ycoef, order, t=0.0):
    """One-shot convenience wrapper around :class:`TaylorODE`.

    Parameters
    ----------
    f, kappa : callable
        See :class:`TaylorODE` (``f`` None if n_w = 0).
    w : (n_w,) array_like
        ODE state at t; n_w = len(w).
    ycoef : array_like
        Taylor coefficients of y(t + s).
    order : int
    t : float

    Returns
    -------
    (order + 1,) float ndarray
        c_j of κ(t + s, w(t + s)) = Σ c_j s^j.

    Examples
    --------
    w' = -w, κ = w: the coefficients of e^{-s}.

    >>> taylor_coefficients(lambda w, y: -w, lambda t, w: w[0], [1.0], [0.0] * 4, 3)
    array([ 1.        , -1.        ,  0.5       , -0.16666667])
    """
    w = np.asarray(w, dtype=float)
    return TaylorODE(f, kappa, w.size, order).coefficients(w, np.asarray(ycoef, dtype=float), t)
