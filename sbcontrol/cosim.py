"""Closed loop through the FMUs of an example (fmpy), and the SSP writer.

Part of the application package (it imports fmpy and the FMU builder
:mod:`fmus.build`); the master algorithm itself is the core's
:func:`sbcontrol_core.loop.run_master`, driven here by the I/O strategy
:class:`FmuIO` over every FMU of the example (one per role: plant, controller,
and the roles the example declares), wired by name (:func:`wiring`).

Master algorithm (fixed communication step dt, Gauss-Seidel, identical to the
in-process loop of :mod:`sbcontrol_core.loop`): at t_k = k dt, k = 0..K,

1. read the stepped FMUs (plants: no direct feedthrough) and the sampled FMUs
   without inputs (signal sources) at t_k,
2. set the other sampled FMUs' (controllers') inputs from them and read their outputs
   (a controller evaluates at the first read after its inputs changed),
3. record row k (diagnostics from the plant outputs, as in-process),
4. if k < K: set the stepped FMUs' inputs (held over the step), doStep(t_k, dt) on
   every FMU.

With ``hold_order`` p > 0 (an input polynomial over the sample, parabolic n_w = 0)
the master also reads u', .., u^(p) at t_k from the source of every input of a
stepped FMU (fmi2GetRealOutputDerivatives) and hands them to it
(fmi2SetRealInputDerivatives) before its doStep, as the in-process loop does;
``hold_dt`` is set to dt.

``fast=True`` marshals through preallocated ctypes arrays and calls
fmi2GetReal/fmi2SetReal/fmi2DoStep directly; ``fast=False`` uses fmpy's per-call
``getReal``/``setReal``/``doStep`` (list conversions each call).  Both give
identical numbers.
"""
from __future__ import annotations

import ctypes
import itertools
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np

from sbcontrol_core.base import DEFAULT_M, PlantOutputs, SbcontrolError
from sbcontrol_core.examples import plant_parameters, resolve_parameters
from sbcontrol_core.linalg import all_finite
from sbcontrol_core.loop import Recorder, run_master, sample_count, with_hold_span

__all__ = ["run_fmu_closed_loop", "ensure_fmus", "FmuInstance", "FmuIO", "wiring",
           "write_ssp", "ssp_parameter_set", "parameter_assignments"]


def ensure_fmus(example, M=DEFAULT_M, fmu_dir=None, module=None, extra_files=(), rebuild=False):
    """Paths {kind: fmu} of ``example``'s FMI 2 FMUs at ``M`` (kind = role name);
    (re)build them if missing, stale or ``rebuild``."""
    from fmus import build
    out_dir = Path(fmu_dir) if fmu_dir is not None else build.default_build_dir(M)
    if rebuild or not build.is_fresh(example.name, out_dir, extra_files):
        build.build_example(example.name, M, out_dir, module=module, extra_files=extra_files)
    return build.fmu_paths(example.name, out_dir, module=module)   # {role: path}


def parameter_assignments(example, values, role):
    """[(fmu variable name, value, is_integer)] for the parameters ``role`` reads."""
    wanted = example.role(role).parameter_names(example)
    out = []
    for p in example.parameters:
        if p.name not in wanted:
            continue
        vals = values[p.name] if p.size else (values[p.name],)
        out += [(name, int(v) if p.integer else float(v), p.integer)
                for name, v in zip(p.names(), vals)]
    return out


_COUNTER = itertools.count(1)
_LOG_SINKS = {}      # instance name -> message list of the live FmuInstance
_CALLBACKS = []


def _callbacks():
    """One process-wide fmi2CallbackFunctions with fmpy's formatting proxy.

    fmpy's native logger proxy keeps a single global pointer to the Python
    logger; per-instance callbacks would leave it dangling once an instance is
    gone (a later FMU's log message then crashes the process).  So one logger,
    kept alive forever, dispatches by instance name (others are printed as
    fmpy does).
    """
    if _CALLBACKS:
        return _CALLBACKS[0]
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    def _log(env, name, status, category, message):
        name = (name or b"").decode(errors="replace")
        entry = (int(status), (category or b"").decode(errors="replace"),
                 (message or b"").decode(errors="replace"))
        sink = _LOG_SINKS.get(name)
        if sink is not None:
            sink.append(entry)
        else:
            label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][min(entry[0], 5)]
            print(f"[{label}] {entry[2]}")

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(_log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(cb))
    except Exception:       # pragma: no cover - the proxy only formats varargs
        pass
    _CALLBACKS.append(cb)
    return cb


class FmuInstance:
    """One FMI 2 co-simulation instance through fmpy, with collected log messages."""

    def __init__(self, path, instance_name, unzip_root=None, logging_on=True):
        instance_name = f"{instance_name}#{next(_COUNTER)}"   # unique: routes the log
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        self.path = Path(path)
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages = []
        self._unzip = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="sbc_fmu_", dir=unzip_root))

        _LOG_SINKS[instance_name] = self.messages
        self._instance_name = instance_name
        self._callbacks = _callbacks()
        cb = self._callbacks
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        try:
            self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
        except Exception as exc:
            shutil.rmtree(self._unzip, ignore_errors=True)
            raise SbcontrolError(f"cannot instantiate {self.path.name}: {exc}; FMU log: "
                                 f"{[m for _, _, m in self.messages]}") from exc
        self._buffers = {}

    # -- plain fmpy calls -----------------------------------------------------------
    def call(self, what, *args, **kwargs):
        """fmpy call; non-OK status -> SbcontrolError with the FMU's log."""
        try:
            return getattr(self.fmu, what)(*args, **kwargs)
        except Exception as exc:
            log = "; ".join(m for _, _, m in self.messages[-5:])
            raise SbcontrolError(f"{self.md.modelName}.{what} failed: {exc}"
                                 + (f" -- FMU log: {log}" if log else "")) from exc

    def initialize(self, assignments=(), start_time=0.0):
        self.call("setupExperiment", startTime=start_time)
        reals = [(self.vr[n], v) for n, v, is_int in assignments if not is_int]
        ints = [(self.vr[n], v) for n, v, is_int in assignments if is_int]
        if reals:
            self.call("setReal", [r for r, _ in reals], [v for _, v in reals])
        if ints:
            self.call("setInteger", [r for r, _ in ints], [v for _, v in ints])
        self.call("enterInitializationMode")
        self.call("exitInitializationMode")
        errors = [m for s, _, m in self.messages if s >= 3]
        if errors:
            raise SbcontrolError(f"{self.md.modelName}: initialization failed: {errors[-1]}")

    def vrs(self, names):
        return [self.vr[n] for n in names]

    def getter(self, names):
        """Callable returning the values of ``names`` through fmpy's ``getReal``."""
        vr = self.vrs(names)
        return lambda: np.array(self.call("getReal", vr))

    def setter(self, names):
        """Callable setting the values of ``names`` through fmpy's ``setReal``."""
        vr = self.vrs(names)
        return lambda values: self.call("setReal", vr, [float(v) for v in values])

    # -- fast path -----------------------------------------------------------------
    def raw(self, fname):
        """The ctypes function (argtypes set by fmpy): no status check, no call logging."""
        return self.fmu._functions[fname]

    def bare(self, fname):
        """The C function without argument conversion (no argtypes; returns the status
        int): call it with ctypes objects only (:meth:`handle`, ``c_size_t``, arrays),
        which saves the conversions of every argument on every call."""
        f = type(self.raw(fname))((fname, self.fmu.dll))
        f.restype = ctypes.c_int
        return f

    def handle(self):
        """The instance pointer as a ctypes object (for :meth:`bare` functions)."""
        return ctypes.c_void_p(self.fmu.component)

    def _marshal(self, names, fname):
        """(value references, count, ctypes buffer, numpy view of it, bare function):
        ctypes objects throughout (see :meth:`bare`)."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference
        n = len(names)
        vr = (fmi2ValueReference * n)(*self.vrs(names))
        buf = (fmi2Real * n)()
        return vr, ctypes.c_size_t(n), buf, np.ctypeslib.as_array(buf), self.bare(fname)

    def fast_getter(self, names):
        """Callable returning a numpy view of the values of ``names`` (one FMI call); its
        ctypes buffer is ``getter.buffer`` (rewritten by every call)."""
        vr, n, buf, arr, get = self._marshal(names, "fmi2GetReal")
        comp = self.handle()

        def getter():
            get(comp, vr, n, buf)
            return arr
        getter.buffer = buf
        self._buffers[id(getter)] = (vr, buf)
        return getter

    def fast_setter_from(self, names, source, offset):
        """Callable (no arguments) setting ``names`` from ``source`` (a ctypes fmi2Real
        array, e.g. a fast getter's buffer) at entries ``offset``, ``offset + 1``, ...:
        one FMI call, no copy."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference
        n = len(names)
        if offset < 0 or offset + n > len(source):
            raise ValueError(f"{n} values from entry {offset} of a buffer of {len(source)}")
        vr = (fmi2ValueReference * n)(*self.vrs(names))
        at = ctypes.cast(ctypes.addressof(source) + offset * ctypes.sizeof(fmi2Real),
                         ctypes.POINTER(fmi2Real))
        set_, comp, n = self.bare("fmi2SetReal"), self.handle(), ctypes.c_size_t(n)

        def setter():
            set_(comp, vr, n, at)
        self._buffers[id(setter)] = (vr, source, at)
        return setter

    def fast_setter(self, names):
        """Callable setting the values of ``names`` from an array (one FMI call)."""
        vr, n, buf, arr, set_ = self._marshal(names, "fmi2SetReal")
        comp = self.handle()

        def setter(values):
            arr[:] = values
            set_(comp, vr, n, buf)
        self._buffers[id(setter)] = (vr, buf)
        return setter

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:
            pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass
        shutil.rmtree(self._unzip, ignore_errors=True)
        _LOG_SINKS.pop(self._instance_name, None)


def check_derivative_capabilities(source_md, target_md, p):
    """SbcontrolError unless ``source`` can give and ``target`` take an input polynomial
    of degree ``p`` (maxOutputDerivativeOrder, canInterpolateInputs)."""
    c_max = int(source_md.coSimulation.maxOutputDerivativeOrder or 0)
    if c_max < p or not target_md.coSimulation.canInterpolateInputs:
        raise SbcontrolError(
            f"hold_order = {p} needs a controller FMU with maxOutputDerivativeOrder >= {p} "
            f"(has {c_max}) and a plant FMU with canInterpolateInputs "
            f"(has {target_md.coSimulation.canInterpolateInputs}): rebuild the FMUs with the "
            f"native binary (a C compiler; not SBCONTROL_STOCK_BINARY=1)")


def wiring(mds):
    """Connections of FMUs wired by name: {(role, input): (source role, output)}.

    ``mds``: {role: fmpy model description}.  Every input must be the output of the
    same name of exactly one other FMU."""
    outs = {r: {v.name for v in md.modelVariables if v.causality == "output"}
            for r, md in mds.items()}
    conn = {}
    for role, md in mds.items():
        for v in md.modelVariables:
            if v.causality != "input":
                continue
            src = [r for r in mds if r != role and v.name in outs[r]]
            if len(src) != 1:
                raise SbcontrolError(f"input {role}.{v.name} must be the output of exactly one "
                                     f"other FMU, found {src}")
            conn[(role, v.name)] = (src[0], v.name)
    return conn


def _group_index(names):
    """[(group name, indices)] of FMU variables ``names`` (``x[1,0]`` -> group ``x``), in
    order of appearance: ``{g: values[idx] for g, idx in ...}`` are the groups' values."""
    groups = {}
    for k, n in enumerate(names):
        groups.setdefault(n.split("[")[0], []).append(k)
    return [(g, np.array(idx, dtype=np.intp)) for g, idx in groups.items()]


def _as_range(idx):
    """``slice(a, b)`` if the indices are ``a, a + 1, .., b - 1`` (a copy of that slice
    is what fancy indexing gives, for less), else ``idx``."""
    idx = np.asarray(idx, dtype=np.intp)
    if idx.size and (idx == np.arange(idx[0], idx[0] + idx.size)).all():
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


def _take(v, sel):
    """``v[sel]`` as a new array (``sel`` from :func:`_as_range`)."""
    return v[sel].copy() if isinstance(sel, slice) else v[sel]


class FmuIO:
    """I/O strategy of :func:`sbcontrol_core.loop.run_master` through the FMUs of an
    example (one per role), wired by name (:func:`wiring`); see the module docstring.

    The plant's outputs are decoded by their names (:meth:`PlantOutputs.from_groups`),
    the controller's ``u`` is the input the loop records, and the controller role's
    ``estimates`` hook turns its monitoring outputs into the diagnostics' ``estimates``.
    """

    def __init__(self, example, instances, M, fast=True, hold_order=0):
        self.example, self.inst, self.M, self.fast = example, dict(instances), int(M), fast
        mds = {r: i.md for r, i in self.inst.items()}
        self.conn = wiring(mds)
        self.outs = {r: [v.name for v in md.modelVariables if v.causality == "output"]
                     for r, md in mds.items()}
        self.ins = {r: [v.name for v in md.modelVariables if v.causality == "input"]
                    for r, md in mds.items()}
        stepped = {r for r in self.inst if example.role(r).stepped}
        self.first = [r for r in self.inst if r in stepped or not self.ins[r]]
        self.later = [r for r in self.inst if r not in self.first]
        self.stepped = [r for r in self.inst if r in stepped and self.ins[r]]
        pos = {r: {n: k for k, n in enumerate(self.outs[r])} for r in self.inst}
        # inputs of role r: (source role, index into its outputs), in input order
        self.src = {r: [(self.conn[(r, n)][0], pos[self.conn[(r, n)][0]][n]) for n in self.ins[r]]
                    for r in self.inst}
        # ... and as one index array per source (every step gathers with these)
        self._gathers = {r: [(s, np.array([k for s2, k in self.src[r] if s2 == s], dtype=np.intp),
                              np.array([i for i, (s2, _) in enumerate(self.src[r]) if s2 == s],
                                       dtype=np.intp))
                             for s in dict.fromkeys(s for s, _ in self.src[r])]
                         for r in self.inst}
        self._plant_groups = _group_index(self.outs["plant"])
        idx = dict(self._plant_groups)
        self._plain_plant = None                 # (w, x, y indices, x_inf index)
        if sorted(idx) in (["w", "x", "x_inf", "y"], ["x", "x_inf", "y"]):
            self._plain_plant = (_as_range(idx.get("w", np.zeros(0, dtype=np.intp))),
                                 _as_range(idx["x"]), _as_range(idx["y"]), int(idx["x_inf"][0]))
        self._plain_slices = self._plain_plant is not None and all(
            isinstance(s, slice) for s in self._plain_plant[:3])
        self._controller_groups = _group_index(self.outs["controller"])
        self.u_idx = _as_range([k for k, n in enumerate(self.outs["controller"])
                                if n.split("[")[0] == "u"])
        self.estimates_of = example.role("controller").estimates
        self.vals, self.estimates = {}, None
        # _feed[r]: sets r's inputs from the values last read (no arguments)
        if fast:
            self._get = {r: i.fast_getter(self.outs[r]) for r, i in self.inst.items()}
            self._set = {r: i.fast_setter(self.ins[r]) for r, i in self.inst.items() if self.ins[r]}
            self._feed = {r: self._fast_feed(r) for r in self._set}
            self._do = [(r, self.inst[r].bare("fmi2DoStep"), self.inst[r].handle())
                        for r in self.first + self.later]
            self._h = (None, None)                  # (dt, ctypes.c_double(dt))
        else:
            self._get = {r: i.getter(self.outs[r]) for r, i in self.inst.items()}
            self._set = {r: i.setter(self.ins[r]) for r, i in self.inst.items() if self.ins[r]}
            self._feed = {r: (lambda r=r: self._set[r](self._gather(r))) for r in self._set}
        self._pass = [self._derivative_passing(r, int(hold_order)) for r in self.stepped]
        self._pass = [f for f in self._pass if f is not None]

    def _derivative_passing(self, role, p):
        """None, or a callable that copies the derivatives 1..p of the inputs of the
        stepped FMU ``role`` at t_k from their sources."""
        if not p:
            return None
        target = self.inst[role]
        calls = []
        for src in dict.fromkeys(self.conn[(role, n)][0] for n in self.ins[role]):
            names = [n for n in self.ins[role] if self.conn[(role, n)][0] == src]
            check_derivative_capabilities(self.inst[src].md, target.md, p)
            calls.append((self.inst[src], [v for v in self.inst[src].vrs(names) for _ in range(p)],
                          [v for v in target.vrs(names) for _ in range(p)],
                          list(range(1, p + 1)) * len(names)))

        if self.fast:
            return self._fast_passing(target, calls)

        def pass_derivatives():
            for source, vr_s, vr_t, orders in calls:
                d = source.call("getRealOutputDerivatives", vr_s, orders)
                target.call("setRealInputDerivatives", vr_t, orders, d)
        return pass_derivatives

    @staticmethod
    def _fast_passing(target, calls):
        """The derivative passing on preallocated ctypes arrays (raw FMI calls)."""
        from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference
        raw = []
        for source, vr_s, vr_t, orders in calls:
            n = len(orders)
            raw.append((source, source.bare("fmi2GetRealOutputDerivatives"), source.handle(),
                        target.bare("fmi2SetRealInputDerivatives"), target.handle(),
                        (fmi2ValueReference * n)(*vr_s), (fmi2ValueReference * n)(*vr_t),
                        (fmi2Integer * n)(*orders), (fmi2Real * n)(), ctypes.c_size_t(n)))

        def pass_derivatives():
            for source, get, sc, set_, tc, vr_s, vr_t, orders, buf, n in raw:
                st = get(sc, vr_s, n, orders, buf)
                if st > 1:                          # as fmpy: a warning is no failure
                    raise SbcontrolError(f"{source.md.modelName}.getRealOutputDerivatives "
                                         f"failed ({st}): {source.messages[-2:]}")
                st = set_(tc, vr_t, n, orders, buf)
                if st > 1:
                    raise SbcontrolError(f"{target.md.modelName}.setRealInputDerivatives "
                                         f"failed ({st}): {target.messages[-2:]}")
        return pass_derivatives

    def _fast_feed(self, r):
        """r's inputs from the fast getter buffer of their one source when they are
        consecutive outputs there, in order (one FMI call, no copy); else gathered."""
        gathers = self._gathers[r]
        if len(gathers) == 1:
            src, idx, _ = gathers[0]
            sel = _as_range(idx)
            if isinstance(sel, slice):
                return self.inst[r].fast_setter_from(self.ins[r], self._get[src].buffer,
                                                     sel.start)
        return lambda: self._set[r](self._gather(r))

    def _gather(self, r):
        gathers = self._gathers[r]
        if len(gathers) == 1:                       # one source (the usual case)
            src, idx, _ = gathers[0]
            return self.vals[src][idx]
        out = np.empty(len(self.src[r]))
        for src, idx, dest in gathers:
            out[dest] = self.vals[src][idx]
        return out

    def outputs(self):
        # the fast getters return a view of their buffer, rewritten only by the next
        # read of the same FMU (next step): everything read from vals is used before
        copy = not self.fast
        for r in self.first:
            self.vals[r] = np.array(self._get[r](), dtype=float) if copy else self._get[r]()
        return self._decode_plant(self.vals["plant"])

    def _decode_plant(self, v):
        """:meth:`PlantOutputs.from_groups` of the plant's output vector, by the index
        arrays of its groups (nothing aliases ``v``: a copy of it per call, or fancy
        indexing)."""
        plain = self._plain_plant
        if plain is not None:                    # w, x, y, x_inf only: built directly
            iw, ix, iy, k = plain
            if self._plain_slices:               # views into this call's copy
                c = v.copy()
                return PlantOutputs(w=c[iw], x=c[ix].reshape(-1, self.M + 1), y=c[iy],
                                    x_inf=float(c[k]))
            return PlantOutputs(w=_take(v, iw), x=_take(v, ix).reshape(-1, self.M + 1),
                                y=_take(v, iy), x_inf=float(v[k]))
        return PlantOutputs.from_groups({g: v[idx] for g, idx in self._plant_groups}, self.M)

    def control(self, t, out):
        copy = not self.fast
        for r in self.later:
            self._feed[r]()
            self.vals[r] = np.array(self._get[r](), dtype=float) if copy else self._get[r]()
        c = self.vals["controller"]
        u = _take(c, self.u_idx)
        if not all_finite(u):
            raise SbcontrolError(f"controller FMU returned u = {u.tolist()} at t = {t}: "
                                 f"{self.inst['controller'].messages[-1:]}")
        if self.estimates_of is not None:
            self.estimates = self.estimates_of({g: c[idx] for g, idx in self._controller_groups},
                                               self.M)
        return u

    def step(self, t, u, dt):
        for r in self.stepped:
            self._feed[r]()
        for f in self._pass:
            f()
        if self.fast:
            if self._h[0] != dt:
                self._h = (dt, ctypes.c_double(dt))
            at, h, yes = ctypes.c_double(t), self._h[1], _TRUE
            for r, fn, comp in self._do:
                st = fn(comp, at, h, yes)
                if st:
                    raise SbcontrolError(f"{r}: doStep at t = {t} failed ({st}): "
                                         f"{self.inst[r].messages[-2:]}")
            return
        for r in self.first + self.later:
            self.inst[r].call("doStep", currentCommunicationPoint=t, communicationStepSize=dt)


_TRUE = ctypes.c_int(1)       # fmi2True (noSetFMUStatePriorToCurrentPoint)


def _check_fmu_parameters(example, values):
    """Reject non-default values of parameters no FMU of the loop reads."""
    read = {n for role in example.role_names
            for n, _, _ in parameter_assignments(example, values, role)}
    for p in example.parameters:
        if not set(p.names()) & read and values[p.name] != p.validate(p.default):
            raise SbcontrolError(f"parameter {p.name} is not read by the FMUs (in-process "
                                 f"only); the FMU loop runs with its default {p.default!r}")


def run_fmu_closed_loop(example, t_end=None, dt=None, M=DEFAULT_M, params=None, progress=None,
                        fmu_dir=None, fast=True, module=None, extra_files=(),
                        plant_params=None):
    """Sampled closed loop of ``example`` through its FMUs (see module docstring).

    Parameters
    ----------
    example : Example
    t_end, dt, M, params, progress
        As :func:`sbcontrol_core.loop.run_closed_loop`.
    fmu_dir : path, optional
        Folder of the FMUs (default ``fmus/build/M<M>``); built first if missing or stale.
    fast : bool
        Marshal through preallocated ctypes arrays (else fmpy's per-call functions);
        the numbers are identical.
    module, extra_files
        The module registering the example and files to bundle (see
        :func:`fmus.build.build_example`).
    plant_params : dict, optional
        The plant FMU's own values of physical parameters (model error; the other FMUs
        get ``params``), see :func:`sbcontrol_core.examples.plant_parameters`.

    Returns
    -------
    ClosedLoopResult
        As in-process, with ``settings["mode"] == "fmu"`` and the FMU paths.

    Raises
    ------
    SbcontrolError
        Bad settings, a parameter no FMU reads set to a non-default value, FMUs that
        cannot pass the input polynomial of ``hold_order``, or a failing FMU call
        (:class:`~sbcontrol_core.loop.ClosedLoopAborted` mid-run).
    """
    t_end = example.t_end if t_end is None else t_end
    dt = example.dt if dt is None else dt
    K = sample_count(t_end, dt)
    values = with_hold_span(example, resolve_parameters(example, params), params, dt)
    plant_values = plant_parameters(example, values, plant_params)
    _check_fmu_parameters(example, values)
    _check_fmu_parameters(example, plant_values)
    paths = ensure_fmus(example, M, fmu_dir, module=module, extra_files=extra_files)
    hold_order = int(values.get("hold_order", 0))
    if hold_order:              # refuse before loading
        from fmpy import read_model_description
        check_derivative_capabilities(read_model_description(str(paths["controller"])),
                                      read_model_description(str(paths["plant"])), hold_order)
    inst = {}
    try:
        for role in example.role_names:
            inst[role] = FmuInstance(paths[role], role)
        for role, i in inst.items():
            i.initialize(parameter_assignments(
                example, plant_values if role == "plant" else values, role))
        rec = run_master(FmuIO(example, inst, M, fast, hold_order),
                         Recorder(example, values, K, dt, progress,
                                  label=f"{example.name} (FMU)"), dt)
        # the result's wall and CPU times are the sample loop's, as in-process: taken
        # before the instances are freed and their folders removed
        return rec.result({"t_end": float(t_end), "dt": float(dt), "M": int(M),
                           "params": values, "plant_params": plant_values, "mode": "fmu",
                           "fmus": {r: str(p) for r, p in paths.items()},
                           "marshalling": "fast" if fast else "fmpy"})
    except SbcontrolError:
        raise
    except Exception as exc:
        raise SbcontrolError(f"FMU closed loop failed: {type(exc).__name__}: {exc}") from exc
    finally:
        for i in inst.values():
            i.close()


# ---------------------------------------------------------------------------- SSP
_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
ET.register_namespace("ssc", _SSC)
ET.register_namespace("ssd", _SSD)
ET.register_namespace("ssv", _SSV)


def _xml_bytes(root):
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _ssv(assignments):
    """A ParameterSet (.ssv) document of [(name, value, is_integer)]."""
    root = ET.Element(f"{{{_SSV}}}ParameterSet", {"version": "1.0", "name": "parameters"})
    params = ET.SubElement(root, f"{{{_SSV}}}Parameters")
    for name, value, is_int in assignments:
        p = ET.SubElement(params, f"{{{_SSV}}}Parameter", {"name": name})
        if is_int:
            ET.SubElement(p, f"{{{_SSV}}}Integer", {"value": str(int(value))})
        else:
            ET.SubElement(p, f"{{{_SSV}}}Real", {"value": repr(float(value))})
    return _xml_bytes(root)


def ssp_parameter_set(example, values):
    """fmpy.ssp ParameterSet of the closed loop (fmpy.ssp ignores SSD ParameterBindings)."""
    from fmpy.ssp.ssd import Parameter, ParameterSet
    ps = ParameterSet(name="parameters")
    for role in example.role_names:
        for name, value, is_int in parameter_assignments(example, values, role):
            p = Parameter(name=f"{role}.{name}")
            p.type, p.value = ("Integer" if is_int else "Real"), value
            ps.parameters.append(p)
    return ps


def write_ssp(example, path, M=DEFAULT_M, params=None, fmu_dir=None, t_end=None, module=None,
              extra_files=()):
    """Write an SSP 1.0 archive of the closed loop.

    SystemStructure.ssd: one component per FMU role (``plant``, ``controller``, and the
    roles the example declares; resources/<role>.fmu), wired by name (:func:`wiring`:
    plant.w/x -> controller.w/x, controller.u -> plant.u, ...), one ParameterBinding
    per component referencing ``resources/<role>.ssv``, DefaultExperiment.
    """
    values = resolve_parameters(example, params)
    paths = ensure_fmus(example, M, fmu_dir, module=module, extra_files=extra_files)
    t_end = example.t_end if t_end is None else t_end
    from fmpy import read_model_description
    mds = {r: read_model_description(str(p)) for r, p in paths.items()}

    root = ET.Element(f"{{{_SSD}}}SystemStructureDescription",
                      {"version": "1.0", "name": f"sbcontrol_{example.name}_closed_loop"})
    system = ET.SubElement(root, f"{{{_SSD}}}System",
                           {"name": "closed_loop", "description": example.description})
    elements = ET.SubElement(system, f"{{{_SSD}}}Elements")
    for role in example.role_names:
        comp = ET.SubElement(elements, f"{{{_SSD}}}Component",
                             {"name": role, "type": "application/x-fmu-sharedlibrary",
                              "source": f"resources/{role}.fmu"})
        conns = ET.SubElement(comp, f"{{{_SSD}}}Connectors")
        for v in mds[role].modelVariables:
            if v.causality in ("input", "output"):
                c = ET.SubElement(conns, f"{{{_SSD}}}Connector",
                                  {"name": v.name, "kind": v.causality})
                ET.SubElement(c, f"{{{_SSC}}}Real",
                              {"unit": v.unit} if getattr(v, "unit", None) else {})
        binds = ET.SubElement(comp, f"{{{_SSD}}}ParameterBindings")
        ET.SubElement(binds, f"{{{_SSD}}}ParameterBinding", {"source": f"resources/{role}.ssv"})
    pairs = [(src, (role, name)) for (role, name), src in wiring(mds).items()]
    connections = ET.SubElement(system, f"{{{_SSD}}}Connections")
    for (a, av), (b, bv) in pairs:
        ET.SubElement(connections, f"{{{_SSD}}}Connection",
                      {"startElement": a, "startConnector": av, "endElement": b,
                       "endConnector": bv})
    units = sorted({v.unit for md in mds.values() for v in md.modelVariables
                    if getattr(v, "unit", None)})
    if units:
        unit_defs = ET.SubElement(root, f"{{{_SSD}}}Units")
        for u in units:
            ET.SubElement(ET.SubElement(unit_defs, f"{{{_SSC}}}Unit", {"name": u}),
                          f"{{{_SSC}}}BaseUnit")
    ET.SubElement(root, f"{{{_SSD}}}DefaultExperiment",
                  {"startTime": "0.0", "stopTime": repr(float(t_end))})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", _xml_bytes(root))
        for role, p in paths.items():
            z.write(p, f"resources/{role}.fmu")
            z.writestr(f"resources/{role}.ssv",
                       _ssv(parameter_assignments(example, values, role)))
    return path
