"""The FMU variables of one binding: groups over one flat float array, the get/set
semantics, parameter ranges (the first rung of the ladder of :mod:`fmus.binding`).

A :class:`Group` is one FMI 3 variable, or ``size`` FMI 2 scalar variables (value
reference = index into ``values``): the parameters the role reads, its input ports,
the plant outputs (``role.plant_outputs``, :meth:`PlantOutputs.groups`), its output
ports, in this order.  No pythonfmu import here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sbcontrol_core.base import PlantOutputs, SbcontrolBug, entry_descriptions
from sbcontrol_core.examples import Parameter
from sbcontrol_core.linalg import all_finite

from .model_description import round_start

__all__ = ["Variables", "Group", "OK", "WARNING", "DISCARD", "ERROR", "FATAL"]

OK, WARNING, DISCARD, ERROR, FATAL = range(5)    # fmi2Status / fmi3Status values

# the flags shared with the native FMI 2 binary (fmus/native/sbc_native.h SbcShared:
# SBC_SH_*), entries of Variables._flags
DIRTY, READ_HOOK, DEGREE, STEP_READY, RESAMPLE, N_FLAGS = range(6)


def _block(mask):
    """A slice over the True entries of ``mask`` if they are consecutive, else indices."""
    idx = np.flatnonzero(mask)
    if idx.size and idx[-1] - idx[0] + 1 == idx.size:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


@dataclass(frozen=True)
class Group:
    """A block of consecutive entries of ``Binding.values``: one FMI 3 variable, or
    ``size`` FMI 2 scalar variables named ``names``."""

    name: str
    start: int
    shape: tuple
    causality: str            # "parameter", "input" or "output"
    names: tuple              # FMI 2 scalar names
    descriptions: tuple       # per entry
    unit: str | None = None
    integer: bool = False
    parameter: Parameter | None = None

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def slice(self) -> slice:
        return slice(self.start, self.start + self.size)


class Variables:
    """The variables of an FMU role: groups, values, get and set.

    Parameters
    ----------
    example : Example
    role : FmuRole
    M : int
        Sample count of the interface (z_j = j/M).
    layout : dict
        Build-time start values (see :func:`fmus.naming.layout_from_plant`).
    log : callable
        ``log(message, status)`` of the adapter.
    """

    #: the sentence an input's description ends with (how it is applied over a step)
    input_note = ""

    def __init__(self, example, role, M, layout, log):
        self.example, self.role, self.M, self.layout = example, role, int(M), dict(layout)
        # values (below) and these flags are shared with the native binary
        # (:meth:`shared_buffers`): never rebound, only written in place
        self._flags = np.zeros(N_FLAGS, dtype=np.int64)
        self._flag = memoryview(self._flags)     # int access without numpy scalars
        self._clocks = np.array([0.0, np.nan])   # the time t, the step size last checked
        self._clock = memoryview(self._clocks)
        self._log = log
        wanted = self.role.parameter_names(self.example)
        self.parameters = [p for p in self.example.parameters if p.name in wanted]
        self.groups: list[Group] = []
        self._starts: list = []
        for p in self.parameters:
            self._parameter_group(p)
        for port in self.role.inputs:
            self._port_group(port, "input", self._layout_start(port))
        first, n_groups = len(self._starts), len(self.groups)
        if self.role.plant_outputs:
            self._plant_output_groups()
        # PlantOutputs of the groups w, x, y, x_inf only: written group by group
        plant = {g.name: g for g in self.groups[n_groups:]}
        self._plain_plant = None        # (slices of w, x, y, index of x_inf, their sizes)
        if sorted(plant) in (["w", "x", "x_inf", "y"], ["x", "x_inf", "y"]):
            w = plant.get("w") or Group("w", first, (0,), "output", (), ())
            self._plain_plant = (w.slice, plant["x"].slice, plant["y"].slice,
                                 plant["x_inf"].start,
                                 (w.size, plant["x"].size, plant["y"].size))

        for port in self.role.outputs:
            self._port_group(port, "output", self._layout_start(port))
        self.out_slice = slice(first, len(self._starts))   # every output
        self._index_values()
        self.initialized, self.dirty = False, True
        self._vr_cache: dict = {}
        # per-step work reads these (no group search by name, no boolean-mask indexing)
        # (name, slice, shape; None: the slice's own 1-D shape, no reshape)
        self._in_ports = [(p.name, self.group(p.name).slice,
                           None if tuple(p.dims(self.M)) == (self.group(p.name).size,)
                           else p.dims(self.M)) for p in self.role.inputs]
        self._out_ports = [(p.name, self.group(p.name).slice, self.group(p.name).size)
                           for p in self.role.outputs]
        self._in_block = _block(self.is_input)
        self._out_block = _block(self.is_output)

    def _group(self, name, shape, causality, names, descriptions, starts, unit=None,
               integer=False, parameter=None):
        unit = unit if unit and unit != "1" else None
        g = Group(name, len(self._starts), tuple(shape), causality, tuple(names),
                  tuple(descriptions), unit, integer, parameter)
        self._starts.extend(np.broadcast_to(np.asarray(starts, float).ravel(),
                                            (len(names),)).tolist())
        self.groups.append(g)
        return g

    def _parameter_group(self, p):
        rng = (f" [{p.lower:g}, {p.upper:g}]"
               if np.isfinite(p.lower) or np.isfinite(p.upper) else "")
        names = p.names()
        descs = [p.description + (f" (entry {i + 1})" if p.size else "") + rng
                 for i in range(len(names))]
        self._group(p.name, (p.size,) if p.size else (), "parameter", names, descs,
                    p.default if p.size else (p.default,), None if p.integer else p.unit,
                    p.integer, p)

    def _layout_start(self, port):
        """The build-time value of the variable of the same name (``u_start``, a plant
        output), or None."""
        lay = self.layout
        given = lay.get(f"{port.name}_start") or lay.get("outputs", {}).get(port.name)
        return None if given is None or not np.size(given) else given

    def _port_group(self, port, causality, start):
        start = port.start if start is None else start
        note = self.example.sample_note if port.samples else ""
        descs = port.descriptions(self.M, note)
        if causality == "input" and self.input_note:
            descs = [f"{d} ({self.input_note})" for d in descs]
        self._group(port.name, port.dims(self.M), causality, port.names(self.M), descs, start,
                    port.unit)

    def _plant_output_groups(self):
        out = PlantOutputs.from_groups(self.layout["outputs"], self.M)
        units = self.example.units
        for g in out.groups(self.example.output_descriptions):
            note = self.example.sample_note if g.samples else ""
            self._group(g.name, g.shape, "output", g.names,
                        entry_descriptions(g.description, g.shape, g.samples, note),
                        g.values, units.get(g.name) or units.get(PlantOutputs.UNIT_OF.get(g.name)))

    @property
    def values(self) -> np.ndarray:
        """Every variable's value by value reference (FMI 2) / entry (FMI 3); written in
        place only (the native binary holds its memory)."""
        return self._values

    @property
    def t(self) -> float:
        """The instance's time (start time plus the accepted steps; shared with the native
        binary, which advances a sampled role with nothing to evaluate itself)."""
        return self._clock[0]

    @t.setter
    def t(self, value) -> None:
        self._clock[0] = value

    @property
    def dirty(self) -> bool:
        """Inputs changed since the outputs were last evaluated (the native binary sets
        it when it sets inputs itself)."""
        return self._flag[DIRTY] != 0

    @dirty.setter
    def dirty(self, value) -> None:
        self._flag[DIRTY] = 1 if value else 0

    @property
    def _checked_step(self) -> float:
        """The master step size last checked (:meth:`Binding.check_master_step`; NaN: none)."""
        return self._clock[1]

    @_checked_step.setter
    def _checked_step(self, h) -> None:
        self._clock[1] = h

    @property
    def _degree(self) -> int:
        """Degree of the input polynomial of the next step: the highest order with a
        non-zero input derivative (0: the inputs are held).  Kept with every change of
        ``derivatives`` (the native binary sets it when it sets derivatives itself)."""
        return self._flag[DEGREE]

    @_degree.setter
    def _degree(self, p) -> None:
        self._flag[DEGREE] = int(p)

    def _index_values(self):
        self._values = np.array(self._starts, dtype=float)
        n = self.values.size
        self.is_input, self.is_param = np.zeros(n, bool), np.zeros(n, bool)
        self.is_integer, self.is_output = np.zeros(n, bool), np.zeros(n, bool)
        self._param_of = {}
        for g in self.groups:
            if g.causality == "input":   # the start an importer reads from the XML is the value
                text = " ".join(repr(float(v)) for v in self.values[g.slice])
                self.values[g.slice] = [float(v) for v in round_start(text).split()]
            self.is_input[g.slice] = g.causality == "input"
            self.is_param[g.slice] = g.causality == "parameter"
            self.is_output[g.slice] = g.causality == "output"
            self.is_integer[g.slice] = g.integer
            for k in range(g.size if g.parameter is not None else 0):
                self._param_of[g.start + k] = g.parameter
        self.start_values = self.values.copy()

    def group(self, name: str) -> Group:
        """The group (variable) called ``name``."""
        for g in self.groups:
            if g.name == name:
                return g
        raise KeyError(name)

    def names(self) -> list:
        """FMI 2 scalar names by value reference."""
        return [n for g in self.groups for n in g.names]

    def _inputs(self) -> dict:
        """{input port name: a copy of its values, shaped as the port}."""
        v, out = self._values, {}
        for name, sl, dims in self._in_ports:
            out[name] = v[sl].copy() if dims is None else v[sl].reshape(dims).copy()
        return out

    def _inputs_finite(self) -> bool:
        return all_finite(self._values[self._in_block])

    def _outputs_finite(self) -> bool:
        return all_finite(self._values[self._out_block])

    def _store_outputs(self, out) -> None:
        v = self._values
        for name, sl, size in self._out_ports:
            vals = np.asarray(out[name], dtype=float).ravel()
            if vals.size != size:
                raise SbcontrolBug(f"output {name} has {vals.size} values, expected {size}")
            v[sl] = vals

    def _write_plain_outputs(self, out) -> bool:
        """Write the plant outputs ``out`` (PlantOutputs) into the values as
        ``out.vector()`` would, group by group; False (nothing written) unless they are
        arrays w, x, y of the declared sizes and x_inf, without eta or extra outputs."""
        plain, w, x, y, eta, nd = self._plain_plant, out.w, out.x, out.y, out.eta, np.ndarray
        if (plain is None or out.extra or type(w) is not nd or type(x) is not nd
                or type(y) is not nd or type(eta) is not nd or eta.size
                or (w.size, x.size, y.size) != plain[4]):
            return False
        sw, sx, sy, k, _ = plain
        v = self._values
        if w.size:
            v[sw] = w.ravel()
        v[sx] = x.ravel()
        v[sy] = y.ravel()
        v[k] = out.x_inf
        return True

    def _bad_inputs(self, t, status) -> bool:
        """Log the non-finite inputs (with ``status``); True if there are any."""
        if self._inputs_finite():
            return False
        bad = [f"input {k} = {v.tolist()}" for k, v in self._inputs().items()
               if not np.isfinite(v).all()]
        self.log(f"doStep at t = {t}: {', '.join(bad)} is not finite; step discarded, "
                 f"state unchanged", status)
        return True

    def log(self, message: str, status: int = OK) -> None:
        try:
            self._log(str(message), status)
        except Exception:           # a host logger must never break a call
            pass

    def lookup(self, vrs, want_real: bool, key=None):
        """Cached (indices, settable mask, all settable, touches an input, touches a
        parameter, selection, touches an output) or None; ``selection`` is a slice when the indices are
        consecutive (a view, no fancy indexing), else the indices.  ``key``: a hashable
        standing for ``vrs`` (the adapter passes the host's bytes, so that a hit converts
        nothing)."""
        key = (tuple(vrs) if key is None else key, want_real, self.initialized)
        hit = self._vr_cache.get(key)
        if hit is not None:
            return hit
        arr = np.asarray(vrs, dtype=np.int64).ravel()
        if arr.size and (arr.min() < 0 or arr.max() >= self.values.size):
            self.log(f"unknown value reference in {arr.tolist()}", ERROR)
            return None
        if arr.size and not (self.is_integer[arr] != want_real).all():
            self.log(f"value references {arr.tolist()} are not all of type "
                     f"{'Real' if want_real else 'Integer'}", ERROR)
            return None
        ok = self.is_input[arr] | (self.is_param[arr] & (not self.initialized))
        sel = arr
        if arr.size and (arr == np.arange(arr[0], arr[0] + arr.size)).all():
            sel = slice(int(arr[0]), int(arr[0]) + arr.size)
        hit = (arr, ok, bool(ok.all()), bool(self.is_input[arr].any()),
               bool(self.is_param[arr].any()), sel, bool(self.is_output[arr].any()))
        if len(self._vr_cache) < 256:
            self._vr_cache[key] = hit
        return hit

    def get(self, vrs, want_real=True, key=None):
        """Values of ``vrs`` (array; a view for consecutive references, valid until the
        next call) and a status."""
        hit = self.lookup(vrs, want_real, key)
        if hit is None:
            return np.full(len(vrs), np.nan), ERROR
        self._before_read(hit)
        return self.values[hit[5]], OK

    def _before_read(self, hit):
        """Hook before the values of a :meth:`lookup` hit are read (a sampled role
        evaluates stale outputs)."""

    def set(self, vrs, values, want_real=True, key=None) -> int:
        hit = self.lookup(vrs, want_real, key)
        if hit is None:
            return ERROR
        arr, ok, all_ok, any_input, any_param, sel, _ = hit
        vals = np.asarray(values, dtype=float).ravel()
        if vals.size != arr.size:
            self.log(f"{arr.size} value references but {vals.size} values", ERROR)
            return ERROR
        if all_ok and not any_param:            # inputs: the per-step case
            self.values[sel] = vals
            if any_input:
                self.dirty = True
            if all_finite(self.values[sel]):
                return OK
            bad = [self.names()[v] for v, x in zip(arr, vals) if not math.isfinite(x)]
            self.log(f"non-finite value set for {bad}; the next doStep will return "
                     f"Discard unless valid values are set", WARNING)
            return WARNING
        status = OK
        if any_param:
            bad = self._out_of_range(arr, vals)
            if bad:
                self.log(f"parameter values rejected (unchanged): "
                         f"{'; '.join(m for _, m in bad)}", ERROR)
                keep = ~np.isin(arr, [v for v, _ in bad])
                arr, vals, ok = arr[keep], vals[keep], ok[keep]
                all_ok = bool(ok.all())
                status = ERROR
        if all_ok:
            self.values[arr] = vals
        else:
            bad = [self.names()[v] for v in arr[~ok]]
            self.log(f"cannot set {bad} now (outputs never; parameters only before "
                     f"exitInitializationMode); ignored", ERROR)
            self.values[arr[ok]] = vals[ok]
            status = ERROR
        if not np.isfinite(vals).all():
            bad = [self.names()[v] for v, x in zip(arr, vals) if not math.isfinite(x)]
            self.log(f"non-finite value set for {bad}; the next doStep will return "
                     f"Discard unless valid values are set", WARNING)
            status = max(status, WARNING)
        if any_input:
            self.dirty = True
        return status

    def _out_of_range(self, arr, vals):
        """(value reference, message) of parameter entries outside their declared range
        (or non-finite, or non-integer for Integer parameters)."""
        bad = []
        for v, x in zip(arr, vals):
            if not self.is_param[v]:
                continue
            prm, name = self._param_of[v], self.names()[v]
            if not math.isfinite(x):
                bad.append((v, f"{name} = {x} (not finite)"))
            elif x < prm.lower or x > prm.upper:
                bad.append((v, f"{name} = {x:g} (outside [{prm.lower:g}, {prm.upper:g}])"))
            elif prm.integer and x != round(x):
                bad.append((v, f"{name} = {x:g} (not an integer)"))
        return bad

    def bounds(self) -> dict:
        """{variable name: (min, max)} of every parameter entry with a finite bound."""
        return {n: (g.parameter.lower, g.parameter.upper) for g in self.groups
                if g.parameter is not None
                and (np.isfinite(g.parameter.lower) or np.isfinite(g.parameter.upper))
                for n in g.names}
