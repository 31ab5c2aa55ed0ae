"""FMI 3.0 adapters (pythonfmu3) with array variables.

* :class:`PlantCS3`  - co-simulation plant (``plant.step`` per doStep, ZOH input)
* :class:`PlantME3`  - model-exchange plant: the semi-discretized PDE-ODE as
  continuous states ``s`` with derivatives ``der(s)`` (see :mod:`fmus.me_bridge`);
  the importer's integrator advances it
* :class:`ControllerCS3` - sampled controller, same semantics as the FMI 2 one

Variables: ``u`` (scalar, or array [m]), ``w`` [n_w], ``x`` [M+1] (or [n_x, M+1]),
``y`` [n_y], ``x_inf``, ``eta`` [n_eta]; parameters as scalars or arrays.  As in
:mod:`fmus.adapter`, a generated slave module sets EXAMPLE, EXAMPLE_MODULE, M,
LAYOUT; exceptions never reach pythonfmu3 (logged, doStep returns False).
"""
from __future__ import annotations

import pickle
import traceback

import numpy as np
from pythonfmu3 import (CoSimulation, DefaultExperiment, Dimension, Fmi3Causality, Fmi3Initial,
                        Fmi3SlaveBase, Fmi3Status, Fmi3Variability, Float64, Int32, ModelExchange)

from .adapter import load_example
from .naming import Layout

__all__ = ["PlantCS3", "PlantME3", "ControllerCS3"]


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


class _Base3(Fmi3SlaveBase):
    ROLE = ""
    EXAMPLE = None
    EXAMPLE_MODULE = None
    M = 30
    LAYOUT = None

    def _plant_input(self, description):
        """Register the plant input array ``u`` (scalar if the example has one input)."""
        lay = self.layout
        start = ((lay.u_start or (0.0,) * lay.n_u) if self._u_shape()
                 else (lay.u_start or (0.0,))[0])
        self._arr("u", self._u_shape(), "input", start, description)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.example = load_example(self.EXAMPLE_MODULE, self.EXAMPLE)
        self.layout = Layout.from_dict(self.LAYOUT)
        self.modelName = type(self).__name__
        self.author, self.license, self.version = "sbcontrol", "MIT", "0.1.0"
        self.description = (f"sbcontrol {self.example.name} {self.ROLE} (FMI 3, M = {self.M}): "
                            f"{self.example.description}")
        self.default_experiment = DefaultExperiment(start_time=0.0,
                                                    stop_time=float(self.example.t_end),
                                                    step_size=float(self.example.dt))
        self.time = 0.0
        self._error = None
        self._initialized = False
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time"))
        self._pv = {}
        self._params = [p for p in self.example.parameters if p.target in (self.ROLE, "both")]
        for p in self._params:
            self._pv[p.name] = np.array(p.default, dtype=float) if p.size else p.default
            kind = Int32 if p.integer else Float64
            kw = {"dimensions": [Dimension(start=str(p.size))]} if p.size else {}
            self.register_variable(kind(
                p.name, causality=Fmi3Causality.parameter, variability=Fmi3Variability.fixed,
                initial=Fmi3Initial.exact, description=f"{p.description} [{p.unit}]",
                getter=self._pget(p), setter=self._pset(p), **kw))
        self._core = None
        self._built = None

    # parameters ----------------------------------------------------------------
    def _pget(self, p):
        if p.size:
            return lambda: np.asarray(self._pv[p.name], dtype=float).tolist()
        return lambda: self._pv[p.name]

    def _pset(self, p):
        def setter(v):
            if self._initialized:
                self.log(f"parameter {p.name} set after initialization; ignored",
                         Fmi3Status.error)
                return
            self._pv[p.name] = np.asarray(v, dtype=float).copy() if p.size else v
        return setter

    def _values(self):
        values = {p.name: p.validate(p.default) for p in self.example.parameters}
        for p in self._params:
            v = self._pv[p.name]
            values[p.name] = p.validate(tuple(np.ravel(v)) if p.size else v)
        return values

    def _build(self):
        values = self._values()
        key = pickle.dumps(sorted(values.items()))
        if key != self._built:
            self._core = self._make_core(values)
            self._built = key

    def _fail(self, where, exc, sticky=True):
        msg = f"{where}: {type(exc).__name__}: {exc}"
        if not isinstance(exc, ValueError):
            msg += "\n" + traceback.format_exc(limit=6)
        if sticky:
            self._error = msg
        self.log(msg, Fmi3Status.error)
        return False

    def _arr(self, name, shape, causality, start, description, initial=None):
        setattr(self, name, np.array(start, dtype=float).reshape(shape) if shape else float(start))
        dims = [Dimension(start=str(n)) for n in shape] if shape else []
        if causality == "input":
            caus, ini = Fmi3Causality.input, None
        elif causality == "output":
            caus, ini = Fmi3Causality.output, Fmi3Initial.exact
        else:
            caus, ini = Fmi3Causality.local, initial
        var = Float64(name, causality=caus, variability=Fmi3Variability.continuous,
                      initial=ini, description=description, dimensions=dims,
                      getter=self._getter(name, bool(shape)), setter=self._setter(name, shape))
        self.register_variable(var)
        return var

    def _getter(self, name, is_array):
        def get():
            self._before_get()
            v = getattr(self, name)
            return np.asarray(v, dtype=float).ravel().tolist() if is_array else float(v)
        return get

    def _setter(self, name, shape):
        def set_(v):
            setattr(self, name, np.asarray(v, dtype=float).reshape(shape).copy() if shape
                    else float(v))
            self._after_set(name)
        return set_

    def _before_get(self):
        pass

    def _after_set(self, name):
        pass

    def _plant_outputs(self, start):
        lay = self.layout
        xshape = (lay.M + 1,) if lay.n_x == 1 else (lay.n_x, lay.M + 1)
        if lay.n_w:          # n_w = 0 (no ODE): no w variable rather than a 0-size array
            self._arr("w", (lay.n_w,), "output", lay.w_start, "ODE state w(t)")
        self._arr("x", xshape, "output", lay.x_start,
                  f"PDE state x(z_j, t) at z_j = j/{lay.M}, j = 0..{lay.M}")
        self._arr("y", (lay.n_y,), "output", lay.y_start, "boundary values the ODE sees")
        self._arr("x_inf", (), "output", lay.x_inf_start, "sup_z |x(z, t)|")
        if lay.n_eta:
            self._arr("eta", (lay.n_eta,), "output", lay.eta_start, "measurement x_+(1, t)")

    def _write_outputs(self, out):
        lay = self.layout
        if lay.n_w:
            self.w = np.asarray(out["w"], dtype=float).reshape(lay.n_w)
        self.x = np.asarray(out["x"], dtype=float).reshape(self.x.shape)
        self.y = np.asarray(out["y"], dtype=float).reshape(lay.n_y)
        self.x_inf = float(out["x_inf"])
        if lay.n_eta:
            self.eta = np.asarray(out["eta"], dtype=float).reshape(lay.n_eta)

    def _u_shape(self):
        return () if self.layout.n_u == 1 else (self.layout.n_u,)

    def _u_vec(self):
        return np.atleast_1d(np.asarray(self.u, dtype=float)).copy()

    # FMI -------------------------------------------------------------------------
    def setup_experiment(self, start_time):
        self.time = float(start_time)

    def exit_initialization_mode(self):
        try:
            self._build()
            self._after_init()
        except Exception as exc:
            self._fail("exitInitializationMode (parameters rejected)", exc)
        self._initialized = True

    def _get_fmu_state(self):
        return {"model": self.modelName, "time": self.time, "pv": dict(self._pv),
                "error": self._error,
                "core": self._core.get_state() if self._core is not None else None,
                "vars": {n: np.copy(getattr(self, n)) for n in self._var_attrs()}}

    def _set_fmu_state(self, state):
        try:
            self._pv = dict(state["pv"])
            self._build()
            if state["core"] is not None:
                self._core.set_state(state["core"])
            for n, v in state["vars"].items():
                setattr(self, n, v if np.ndim(v) else float(v))
            self.time, self._error = state["time"], state["error"]
        except Exception as exc:
            self._fail("SetFMUState", exc)

    def _var_attrs(self):
        return [n for n in ("u", "w", "x", "y", "x_inf", "eta", "s") if hasattr(self, n)]

    def to_xml(self, model_options=dict()):
        import hashlib
        import uuid
        from xml.etree.ElementTree import tostring
        root = super().to_xml(model_options)
        root.attrib.pop("generationDateAndTime", None)
        for var in root.find("ModelVariables"):
            if var.get("causality") in ("input", "output") and var.get("start") is not None:
                vals = [float(v) for v in var.get("start").split()]
                var.set("start", " ".join("0" if abs(v) < 1e-9 else f"{v:.8g}" for v in vals))
        root.set("instantiationToken", "")
        digest = hashlib.sha256(tostring(root)).hexdigest()
        root.set("instantiationToken",
                 "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, "sbcontrol3:" + digest))
        return root

    @staticmethod
    def _fmu_state_to_bytes(state):
        return pickle.dumps(state)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return pickle.loads(data)


class PlantCS3(_Base3, CoSimulation):
    ROLE = "plant"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._plant_input("boundary input u(t), held over each step")
        self._plant_outputs(True)
        self._build()
        self._write_outputs(self._core.outputs(self.M))

    def _make_core(self, values):
        return self.example.make_plant(values)

    def _after_init(self):
        self._write_outputs(self._core.outputs(self.M))

    def do_step(self, current_time, step_size):
        if self._error is not None:
            self.log("instance is in error; reset it", Fmi3Status.error)
            return False
        u = self._u_vec()
        if not np.all(np.isfinite(u)):
            self.log(f"input u = {u.tolist()} is not finite; step discarded", Fmi3Status.error)
            return False
        try:
            self._core.step(u, step_size)
            self._write_outputs(self._core.outputs(self.M))
        except ValueError as exc:
            return self._fail(f"doStep at t = {current_time}", exc, sticky=False)
        except Exception as exc:
            return self._fail(f"doStep at t = {current_time}", exc)
        self.time = current_time + step_size
        return True


class PlantME3(_Base3, ModelExchange):
    """Model exchange: continuous state ``s`` = the plant's me_state(), ``der(s)``."""

    ROLE = "plant"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from .me_bridge import bridge
        self._plant_input("boundary input u(t)")
        self._plant_outputs(True)
        self._build()
        self._bridge = bridge(self._core)
        s0 = np.asarray(self._bridge.me_state(), dtype=float)
        self._n_s = s0.size
        svar = self._arr("s", (self._n_s,), "local", s0,
                         "continuous state of the semi-discretized PDE-ODE (plant-specific "
                         "order, e.g. [w, interior nodal values of x])", Fmi3Initial.exact)
        self.der_s = np.zeros(self._n_s)
        self.register_variable(_ArrayDerivative(
            "der(s)", causality=Fmi3Causality.local, variability=Fmi3Variability.continuous,
            description="time derivative of s", dimensions=[Dimension(start=str(self._n_s))],
            derivative=svar.value_reference, getter=lambda: self._derivs().tolist()))
        self._dirty = True

    def _make_core(self, values):
        core = self.example.make_plant(values)
        from .me_bridge import bridge
        self._bridge = bridge(core)
        return core

    def _after_init(self):
        s = np.asarray(self._bridge.me_state(), dtype=float).copy()
        if s.size != self._n_s:
            raise ValueError(f"these parameters give {s.size} continuous states, the FMU "
                             f"declares {self._n_s}: resolution parameters are structural "
                             f"in model exchange (rebuild with other defaults)")
        self.s = s
        self._dirty = True

    def get_number_of_continuous_states(self):
        return self._n_s          # pythonfmu3 0.3.4 counts array variables, not elements

    def _after_set(self, name):
        self._dirty = True

    def _sync(self):
        if self._dirty:
            self._bridge.me_set_state(self.s, self._u_vec())
            self._write_outputs(self._core.outputs(self.M))
            self._dirty = False

    def _before_get(self):
        try:
            self._sync()
        except Exception as exc:
            self._fail("output evaluation", exc, sticky=False)

    def _derivs(self):
        try:
            self._sync()
            d = np.asarray(self._bridge.me_derivatives(self._u_vec()), dtype=float)
            if not np.all(np.isfinite(d)):
                raise ValueError("non-finite derivatives")
            return d
        except Exception as exc:
            self._fail("derivatives", exc, sticky=False)
            return np.full(self._n_s, np.nan)

    def get_continuous_state_derivatives(self):
        return self._derivs().tolist()

    def set_continuous_states(self, values):
        self.s = np.asarray(values, dtype=float).copy()
        self._dirty = True

    def get_continuous_states(self):
        return np.asarray(self.s, dtype=float).tolist()


class ControllerCS3(_Base3, CoSimulation):
    ROLE = "controller"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        lay = self.layout
        xshape = (lay.M + 1,) if lay.n_x == 1 else (lay.n_x, lay.M + 1)
        if lay.n_w:
            self._arr("w", (lay.n_w,), "input", lay.w_start, "measured ODE state w(t_k)")
        self._arr("x", xshape, "input", lay.x_start,
                  f"measured PDE state x(z_j, t_k) at z_j = j/{lay.M}")
        self._arr("u", self._u_shape(), "output", (lay.u_start or (0.0,) * lay.n_u)
                  if self._u_shape() else (lay.u_start or (0.0,))[0],
                  "u(t_k) = control(t_k, w, x), held over the step")
        self._dirty = True
        self._build()

    def _make_core(self, values):
        return self.example.make_controller(values, self.M)

    def _after_init(self):
        self._dirty = True

    def _after_set(self, name):
        if name in ("w", "x"):
            self._dirty = True

    def _evaluate(self, t):
        lay = self.layout
        try:
            w = np.asarray(self.w, dtype=float).copy() if lay.n_w else np.zeros(0)
            u = np.asarray(self._core.control(t, w,
                                              np.asarray(self.x, dtype=float)
                                              .reshape(lay.n_x, lay.M + 1).copy()),
                           dtype=float).ravel()
            if u.shape != (lay.n_u,) or not np.all(np.isfinite(u)):
                raise ValueError(f"controller returned u = {u.tolist()}")
        except Exception as exc:
            self.u = np.full(lay.n_u, np.nan) if self._u_shape() else float("nan")
            return self._fail(f"control at t = {t}", exc, sticky=False)
        self.u = u if self._u_shape() else float(u[0])
        self._dirty = False
        return True

    def _before_get(self):
        if self._dirty and self._initialized and self._error is None:
            self._evaluate(self.time)

    def do_step(self, current_time, step_size):
        if self._error is not None:
            self.log("instance is in error; reset it", Fmi3Status.error)
            return False
        if self._dirty and not self._evaluate(current_time):
            return False
        self.time = current_time + step_size
        return True
