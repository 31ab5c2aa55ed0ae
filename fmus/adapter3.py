"""FMI 3.0 adapters (pythonfmu3) with array variables: variable registration only.

* :class:`CoSimulation3`  - co-simulation FMU of any role (plant, controller,
  signals, ...), the same semantics as FMI 2 (:mod:`fmus.binding`)
* :class:`ModelExchange3` - model-exchange plant: the semi-discretized PDE-ODE
  (:class:`sbcontrol_core.base.ContinuousStatePlant`) as scalar continuous states
  ``s_1 .. s_n`` with derivatives ``der(s_i)``; the importer's integrator advances it

Each :class:`fmus.binding.Group` becomes one variable (``u``, ``w`` [n_w], ``x``
[M+1] or [n_x, M+1], ``y``, ``x_inf``, ``eta``, parameters as scalars or arrays);
values, semantics, errors and the FMU state live in the shared binding.  With the
input polynomial (a core with derivative orders) the controller gives output
derivatives (fmi3GetOutputDerivatives, native binary) and the co-simulation plant has
the inputs ``der(u)``, ``der(u,2)``, ... (FMI 3 has no SetInputDerivatives).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from pythonfmu3.modelexchange import Fmi3UpdateDiscreteStatesResult
from pythonfmu3 import (CoSimulation, DefaultExperiment, Dimension, Fmi3Causality, Fmi3Initial,
                        Fmi3SlaveBase, Fmi3Status, Fmi3Variability, Float64, Int32, ModelExchange)

from sbcontrol_core.base import ContinuousStatePlant, SbcontrolError
from sbcontrol_core.state import check_state, is_dict

from .binding import ERROR, OK, fmi_call, make_binding, weak_logger
from .model_description import add_bounds, reproducible_xml
from .state import StateBytes

__all__ = ["CoSimulation3", "ModelExchange3"]

_STATUS = {0: Fmi3Status.ok, 1: Fmi3Status.warning, 2: Fmi3Status.discard,
           3: Fmi3Status.error, 4: Fmi3Status.fatal}


class _ArrayDerivative(Float64):
    """pythonfmu3 0.3.4 formats the ``derivative`` attribute of an array variable
    like an array start value (TypeError); write it as the plain reference."""

    def to_xml(self):
        attrs = self._Float64__attrs
        der = attrs["derivative"]
        attrs["derivative"] = None
        try:
            node = super().to_xml()
        finally:
            attrs["derivative"] = der
        node.set("derivative", str(der))
        return node


@dataclass
class _DiscreteStatesResult(Fmi3UpdateDiscreteStatesResult):
    """pythonfmu3 0.3.4's result names two flags differently from what its C++ reads
    (discreteStatesNeedUpdate, nominalContinuousStatesChanged), so those output flags
    are never written and a master that starts them at true loops for ever; carry both
    spellings (all False: the plant has no discrete states)."""

    discreteStatesNeedUpdate: bool = False
    nominalContinuousStatesChanged: bool = False


def _fast(where, method, real):
    """A method of the native binary's fast protocol: ``method(vrs, values, real)``."""
    @fmi_call(where)
    def call(self, vrs, values):
        return getattr(self, method)(vrs, values, real)
    return call


class _Base3(StateBytes, Fmi3SlaveBase):
    DESERIALIZE = "fmi3DeserializeFMUState"
    INPUT_DERIVATIVES = True  # co-simulation: der(u) inputs of a stepped role with derivatives
    ROLE = ""
    EXAMPLE = None
    EXAMPLE_MODULE = None
    M = None          # set by the generated slave, as ROLE, EXAMPLE, LAYOUT
    LAYOUT = None

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = type(self).__name__
        # variables and the log callback hold only weak references to the adapter: no
        # reference cycle, so freeing the instance frees its core at once
        self._me = me = weakref.ref(self)
        self.b = make_binding(self.EXAMPLE, self.EXAMPLE_MODULE, self.ROLE, self.M,
                              self.LAYOUT, weak_logger(self, _STATUS))
        ex = self.b.example
        self.author, self.license, self.version = "sbcontrol", "MIT", "0.1.0"
        self.description = (f"sbcontrol {ex.name} {self.ROLE} (FMI 3, M = {self.M}): "
                            f"{ex.description}")
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=float(ex.t_end),
                                                    step_size=float(ex.dt))
        self.time = 0.0
        self._vr_idx = {}               # value reference -> binding indices (fast protocol)
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time",
                                       getter=lambda: me().time,
                                       setter=lambda v: setattr(me(), "time", float(v))))
        for g in self.b.groups:
            if g.size:                  # n_w = 0 (no ODE): no zero-size array variable
                self._register(g)
        self._derivative_inputs = []    # value references of der(u), der(u,2), ...
        if self.b.derivative_order and self.b.role.stepped and self.INPUT_DERIVATIVES:
            self._register_input_derivatives(self.b.group(self.b.role.derivatives))

    def _register(self, g):
        idx = np.arange(g.start, g.start + g.size)
        is_array = bool(g.shape)
        dims = {"dimensions": [Dimension(start=str(n)) for n in g.shape]} if is_array else {}
        if g.causality == "parameter":
            caus, var, ini = Fmi3Causality.parameter, Fmi3Variability.fixed, Fmi3Initial.exact
            desc = f"{g.parameter.description} [{g.parameter.unit}]"
        elif g.causality == "input":
            caus, var, ini = Fmi3Causality.input, Fmi3Variability.continuous, None
            desc = g.descriptions[0] if g.size == 1 else g.name + ": " + g.descriptions[0]
        else:
            caus, var, ini = Fmi3Causality.output, Fmi3Variability.continuous, Fmi3Initial.exact
            desc = g.descriptions[0] if g.size == 1 else g.name + ": " + g.descriptions[0]

        me, b = self._me, self.b

        def get():
            me()._before_get()
            vals, _ = b.get(idx, not g.integer)
            if g.integer:
                return [int(v) for v in vals] if is_array else int(vals[0])
            return vals.tolist() if is_array else float(vals[0])

        def set_(v):
            b.set(idx, np.ravel(np.asarray(v, dtype=float)), not g.integer)
            me()._after_set()

        kind = Int32 if g.integer else Float64
        v = kind(g.name, causality=caus, variability=var, initial=ini, description=desc,
                 getter=get, setter=set_, **dims)
        self.register_variable(v)
        self._vr_idx[v.value_reference] = idx

    def _register_input_derivatives(self, g):
        """FMI 3 has no fmi2SetRealInputDerivatives: u^(m) are input variables
        ``der(u)``, ``der(u,2)``, ... whose ``derivative`` attribute names u^(m-1) (FMI 3.0
        2.4.7.4).  Their values are u^(m)(t_k) at the current communication point and,
        as FMI 2's input derivatives, belong to the next doStep, which consumes them (zero
        afterwards: a master that sets none gets the zero-order hold)."""
        me, b = self._me, self.b
        idx = np.arange(g.start, g.start + g.size)
        dims = {"dimensions": [Dimension(start=str(n)) for n in g.shape]} if g.shape else {}
        below = self.vars[self._vr_of(g.name)].value_reference
        for m in range(1, b.derivative_order + 1):
            name = f"der({g.name})" if m == 1 else f"der({g.name},{m})"

            def get(m=m):
                vals = b.derivatives[m - 1].tolist()
                return vals if g.shape else vals[0]

            def set_(v, m=m):
                vals = np.ravel(np.asarray(v, dtype=float))
                if b.set_input_derivatives(idx, np.full(idx.size, m), vals) != OK:
                    raise SbcontrolError(f"{name}: input derivative rejected (logged)")
                me()._after_set()

            kind = _ArrayDerivative if g.shape else Float64
            v = kind(name, causality=Fmi3Causality.input, variability=Fmi3Variability.continuous,
                     start=[0.0] * g.size if g.shape else 0.0, derivative=below,
                     description=(f"order-{m} time derivative of {g.name} at the communication "
                                  f"point, for the next doStep only (consumed by it)"),
                     getter=get, setter=set_, **dims)
            self.register_variable(v)
            self._derivative_inputs.append(v.value_reference)
            below = v.value_reference

    def _vr_of(self, name):
        return next(vr for vr, v in self.vars.items() if v.name == name)

    def _before_get(self):
        pass

    def _after_set(self):
        pass

    # FMI -------------------------------------------------------------------------
    def setup_experiment(self, start_time):
        self.time = float(start_time)
        self.b.setup_experiment(start_time)

    def exit_initialization_mode(self):
        status = self.b.exit_initialization()
        return max(status, self._after_init() or OK)

    def _after_init(self):
        return OK

    @fmi_call("fmi3DoStep", on_error=lambda self, status, *args: False, sticky=None)
    def do_step(self, current_time, step_size):
        ok = self.b.do_step(current_time, step_size) == OK
        if ok:
            self.time = current_time + step_size
        return ok

    def _get_fmu_state(self):
        return {"binding": self.b.get_state(), "time": float(self.time), "extra": self._extra()}

    @fmi_call("fmi3SetFMUState", on_error=lambda self, status, *args: ERROR)
    def _set_fmu_state(self, state):
        # the status is the native binary's (pythonfmu3's stock binary ignores it); a
        # rejected state is an error: the call failed
        check_state(state, {"binding": is_dict, "time": 0.0, "extra": self._extra()},
                    "FMU state")    # the wrapper's layout first (time finite, extra's shapes)
        status = self.b.set_state(state["binding"])
        if status != OK:
            return ERROR
        self.time = float(state["time"])
        self._set_extra(state["extra"])
        return OK

    def _extra(self):
        return None

    def _set_extra(self, extra):
        pass

    # -- fast array protocol of the native binary (fmus/native/fmi3.c) --------------
    # vrs / values are memoryviews over the host's C arrays (uint32 / float64 or int32),
    # valid during the call only: nothing may keep them.  Results are statuses.
    def _plan(self, vrs):
        """(binding indices of the variables or None, value references) of a vrs view."""
        cache = self.__dict__.setdefault("_plan_cache", {})
        key = bytes(vrs)
        hit = cache.get(key)
        if hit is None:
            refs = memoryview(key).cast("I").tolist()
            parts = [self._vr_idx.get(r) for r in refs]
            # a tuple: the binding's lookup cache is keyed by it without a conversion
            idx = (tuple(np.concatenate(parts).tolist())
                   if parts and all(p is not None for p in parts) else None)
            hit = (idx, refs)
            if len(cache) < 256:
                cache[key] = hit
        return hit

    def _get_into(self, vrs, values, real):
        idx, refs = self._plan(vrs)
        if idx is None:             # time, s_i, der(s_i), der(u,m): the pythonfmu3 getters
            out, status = (self.get_float64(refs) if real else self.get_int32(refs)), OK
        else:
            self._before_get()
            out, status = self.b.get(idx, real)
        if real:
            np.frombuffer(values, dtype=np.float64)[:] = out
        else:
            np.frombuffer(values, dtype=np.int32)[:] = np.nan_to_num(np.asarray(out, float))
        return status

    def _set_from(self, vrs, values, real):
        idx, refs = self._plan(vrs)
        vals = np.frombuffer(values, dtype=np.float64 if real else np.int32)
        if idx is None:
            (self.set_float64 if real else self.set_int32)(refs, vals.tolist())
            return OK
        status = self.b.set(idx, vals.astype(float), real)
        self._after_set()
        return status

    @fmi_call("fmi3GetOutputDerivatives")
    def fmi3_get_output_derivatives_into(self, vrs, orders, values):
        """fmi3GetOutputDerivatives: u^(order)(t_k) of the output polynomial, one block of
        the variable's size per (reference, order) pair (FMI 3.0 4.1.2)."""
        if not (self.b.derivative_order and not self.b.role.stepped):
            self.b.log("output derivatives: not supported by this FMU", ERROR)
            return ERROR
        refs = np.frombuffer(vrs, dtype=np.uint32).tolist()
        order = np.frombuffer(orders, dtype=np.int32)
        parts = [self._vr_idx.get(r) for r in refs]
        if any(p is None for p in parts):
            self.b.log(f"output derivatives: value references {refs} are not all outputs "
                       f"of the binding", ERROR)
            return ERROR
        idx = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        out, status = self.b.get_output_derivatives(
            idx, np.repeat(order, [p.size for p in parts]))
        np.frombuffer(values, dtype=np.float64)[:] = out
        return status

    fmi3_get_float64_into = _fast("fmi3GetFloat64", "_get_into", True)
    fmi3_get_int32_into = _fast("fmi3GetInt32", "_get_into", False)
    fmi3_set_float64_from = _fast("fmi3SetFloat64", "_set_from", True)
    fmi3_set_int32_from = _fast("fmi3SetInt32", "_set_from", False)

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        cs = root.find("CoSimulation")
        if cs is not None:  # pythonfmu3 0.3.4 writes false; the binding takes any step > 0
            cs.set("canHandleVariableCommunicationStepSize", "true")
            if self.b.derivative_order and not self.b.role.stepped:
                cs.set("maxOutputDerivativeOrder", str(self.b.derivative_order))
        if self._derivative_inputs:   # pythonfmu3 lists every Float64 with a derivative as a
            ms = root.find("ModelStructure")    # continuous state: der(u) inputs are not
            drop = {str(vr) for vr in self._derivative_inputs}
            for node in [n for n in ms if n.get("valueReference") in drop]:
                ms.remove(node)
        add_bounds(root, 3, self.b.bounds())
        return reproducible_xml(root, 3)


class CoSimulation3(_Base3, CoSimulation):
    """FMI 3 co-simulation FMU of one role of an example (set by the generated slave)."""


class ModelExchange3(_Base3, ModelExchange):
    """Model exchange: continuous states ``s_1 .. s_n`` = the plant's continuous_state()
    entry by entry, ``der(s_i)``; the role (a stepped one, usually the plant) has the
    input ``u``."""

    ROLE = "plant"
    INPUT_DERIVATIVES = False  # the importer's integrator sets u itself

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        core = self.b.core
        if not isinstance(core, ContinuousStatePlant):
            raise TypeError(f"{type(core).__name__} offers no continuous-state view")
        s0 = np.asarray(core.continuous_state(), dtype=float)
        self._n_s = s0.size
        self.s = s0.copy()
        # one scalar state s_i per entry (FMI 3.0 allows an array state, but FMIL and so
        # pyfmi count one continuous state per <ContinuousStateDerivative> element)
        self._given = {}        # s_i set before fmi3ExitInitializationMode (initial exact)
        self._started = False
        for i in range(self._n_s):
            self._register_state(i)
        self._dirty = True

    def _register_state(self, i):
        me = self._me
        first = i == 0
        svar = Float64(f"s_{i + 1}", causality=Fmi3Causality.local,
                       variability=Fmi3Variability.continuous, initial=Fmi3Initial.exact,
                       description=("continuous state of the semi-discretized PDE-ODE, entry 1 "
                                    "(plant-specific order, e.g. [w, interior nodal values "
                                    "of x])" if first else f"continuous state, entry {i + 1}"),
                       getter=lambda: float(me().s[i]),
                       setter=lambda v: me()._set_state_entry(i, v))
        self.register_variable(svar)
        self.register_variable(Float64(
            f"der(s_{i + 1})", causality=Fmi3Causality.local,
            variability=Fmi3Variability.continuous, description=f"time derivative of s_{i + 1}",
            derivative=svar.value_reference, getter=lambda: float(me()._derivs()[i])))

    def _set_state_entry(self, i, v):
        self.s[i] = float(v)
        if not self._started:
            self._given[i] = float(v)
        self._dirty = True

    def _after_init(self):
        if self.b.error is not None:
            return ERROR
        s = np.asarray(self.b.core.continuous_state(), dtype=float).copy()
        if s.size != self._n_s:
            return self.b.fail("fmi3ExitInitializationMode", SbcontrolError(
                f"these parameters give {s.size} continuous states, the FMU declares "
                f"{self._n_s}: resolution parameters are structural in model exchange "
                f"(rebuild with other defaults)"), sticky=True)
        for i, v in self._given.items():     # start values the importer set win
            s[i] = v
        self.s = s
        self._started = True
        self._dirty = True
        return OK

    def update_discrete_states(self):
        return _DiscreteStatesResult()

    def get_number_of_continuous_states(self):
        return self._n_s          # pythonfmu3 0.3.4 counts array variables, not elements

    def _after_set(self):
        self._dirty = True

    def _u(self):
        return self.b.values[self.b.group("u").slice].copy()

    def _sync(self):
        if self._dirty and self.b.error is None:
            self.b.core.set_continuous_state(self.s, self._u())
            self.b.refresh_outputs()
            self._dirty = False

    @fmi_call("output evaluation")
    def _before_get(self):
        self._sync()

    def _derivs_or_raise(self):
        if self.b.error is not None:
            raise SbcontrolError(self.b.error.splitlines()[0])
        self._sync()
        d = np.asarray(self.b.core.state_derivative(self._u()), dtype=float)
        if not np.all(np.isfinite(d)):
            raise SbcontrolError("non-finite derivatives")
        return d

    @fmi_call("fmi3GetContinuousStateDerivatives",
              on_error=lambda self, status: np.full(self._n_s, np.nan))
    def _derivs(self):
        return self._derivs_or_raise()

    # fast protocol of the native binary: values is a memoryview over the host's array
    @fmi_call("fmi3GetContinuousStateDerivatives", on_error=lambda self, status, *args: ERROR)
    def fmi3_get_continuous_state_derivatives_into(self, values):
        np.frombuffer(values, dtype=np.float64)[:] = self._derivs_or_raise()
        return OK

    def fmi3_get_continuous_states_into(self, values):
        np.frombuffer(values, dtype=np.float64)[:] = self.s
        return OK

    def fmi3_set_continuous_states_from(self, values):
        self.set_continuous_states(np.frombuffer(values, dtype=np.float64))
        return OK

    def get_continuous_state_derivatives(self):
        return self._derivs().tolist()

    def set_continuous_states(self, values):
        self.s = np.asarray(values, dtype=float).copy()
        self._dirty = True

    def get_continuous_states(self):
        return np.asarray(self.s, dtype=float).tolist()

    def _extra(self):
        return {"s": np.asarray(self.s, dtype=float).copy()}

    def _set_extra(self, extra):
        self.s = np.asarray(extra["s"], dtype=float).copy()
        self._dirty = True
