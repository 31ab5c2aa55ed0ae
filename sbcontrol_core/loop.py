"""The sampled closed loop (zero-order hold): one master algorithm, two I/O strategies.

Master algorithm (:func:`run_master`): at every sample instant t_k = k * dt, k = 0..K,

1. read the plant outputs at t_k,
2. evaluate the controller on them: u_k = control(t_k, w(t_k), x(., t_k)),
3. record row k = (t_k, u_k, w(t_k), x_inf(t_k), diagnostics(t_k)) (an observer-based
   controller with an ``estimates()`` method hands them to the diagnostics as the
   keyword ``estimates``, so that they can be compared with the plant's true state),
4. if k < K, advance the plant over [t_k, t_k + dt] with u_k held.

The I/O strategy says how outputs are read, the controller is asked and the plant
is stepped: :class:`CoreIO` calls the core objects in-process; the FMU strategy
of :mod:`sbcontrol.cosim` does the same through fmpy.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from .base import DEFAULT_M, PlantOutputs, SbcontrolError, check_positive

__all__ = ["ClosedLoopResult", "ClosedLoopAborted", "Recorder", "CoreIO", "run_master",
           "run_closed_loop", "sample_count", "with_hold_span"]


@dataclass
class ClosedLoopResult:
    """Recorded closed-loop trajectory.

    Attributes
    ----------
    time : (K+1,) sample instants (s)
    u : (K+1, n_u) input applied from each sample instant on
    w : (K+1, n_w) ODE state
    x_inf : (K+1,) sup-norm of the PDE state
    diagnostics : dict name -> (K+1,) extra columns (e.g. ``varpi``)
    x : (K+1, n_x, M+1) PDE samples at z_j = j/M (for the heat-map plot)
    wall_time : s for the whole loop; controller_time : s per evaluation
    """

    example: str
    time: np.ndarray
    u: np.ndarray
    w: np.ndarray
    x_inf: np.ndarray
    diagnostics: dict
    x: np.ndarray
    wall_time: float = float("nan")
    controller_time: float = float("nan")
    settings: dict = field(default_factory=dict)

    def columns(self):
        """Ordered result columns: name -> (K+1,) array (the CSV layout)."""
        cols = {"time": self.time}
        m, n = self.u.shape[1], self.w.shape[1]
        for i in range(m):
            cols["u" if m == 1 else f"u[{i + 1}]"] = self.u[:, i]
        for i in range(n):
            cols[f"w[{i + 1}]"] = self.w[:, i]
        cols["x_inf"] = self.x_inf
        cols.update(self.diagnostics)
        return cols


def sample_count(t_end, dt):
    """Number K of sample periods; t_end must be an integer multiple of dt."""
    t_end = check_positive("t_end", t_end)
    dt = check_positive("dt", dt)
    K = int(round(t_end / dt))
    if K < 1 or abs(K * dt - t_end) > 1e-9 * max(1.0, t_end):
        raise SbcontrolError(f"t_end={t_end} must be a positive integer multiple of dt={dt}")
    return K


class ClosedLoopAborted(SbcontrolError):
    """A plant or controller call failed mid-run (:func:`run_master`); nothing is lost.

    Attributes
    ----------
    recorder : Recorder
        Holds rows 0..n-1 recorded before the failing call (n may be 0).
    cause : SbcontrolError
        The error of the failing call.
    settings : dict
        Run settings for :attr:`result` (filled in by the caller of run_master).
    """

    def __init__(self, message, recorder, cause):
        super().__init__(message)
        self.recorder, self.cause, self.settings = recorder, cause, {}

    @property
    def result(self):
        """:class:`ClosedLoopResult` of the rows recorded before the failing call."""
        return self.recorder.result(self.settings)


class Recorder:
    """Collects the rows of the master algorithm (shared by the in-process and FMU loops).

    Row k = (t_k, u_k, w(t_k), x_inf(t_k), diagnostics(t_k), x samples), see the
    module docstring.
    """

    def __init__(self, example, values, K, dt, progress=None, label=None):
        self.example, self.values = example, values
        self.times = np.arange(K + 1) * dt
        self.u, self.w, self.x_inf, self.x = [], [], [], []
        self.diag = {name: [] for name in example.diagnostic_names}
        self.controller_time = 0.0
        # progress: factory (total, label) -> object with update(n) and close(), e.g. tqdm
        self._bar = progress(K + 1, label or example.name) if progress else None
        self._wall0 = _time.perf_counter()

    def record(self, k, out, u, estimates=None):
        """Store row k from the plant outputs ``out`` (dict of Plant.outputs) and u_k.

        ``estimates``: the controller's estimates (an observer-based controller's
        ``estimates()`` dict), handed to the example's diagnostics as the keyword
        ``estimates`` (so that they can be compared with the plant's true state).
        """
        extra = {} if estimates is None else {"estimates": estimates}
        diag = self.example.diagnostics(self.times[k], out, u, self.values, **extra)
        self.u.append(u)
        self.w.append(out["w"])
        self.x_inf.append(out["x_inf"])
        self.x.append(out["x"])
        for name, value in diag.items():
            self.diag[name].append(value)
        if self._bar is not None:
            self._bar.update(1)

    def result(self, settings):
        """The :class:`ClosedLoopResult` of the rows recorded so far (closes the bar)."""
        wall = _time.perf_counter() - self._wall0
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        n = len(self.u)
        return ClosedLoopResult(
            example=self.example.name, time=self.times[:n], u=np.array(self.u),
            w=np.array(self.w), x_inf=np.array(self.x_inf, dtype=float),
            diagnostics={k: np.array(v, dtype=float) for k, v in self.diag.items()},
            x=np.array(self.x), wall_time=wall,
            controller_time=self.controller_time / n if n else float("nan"), settings=settings)

    def aborted(self, exc):
        """:class:`ClosedLoopAborted` for ``exc``, keeping the rows recorded before it."""
        n = len(self.u)
        rows = f"after {n} recorded samples (t = 0..{self.times[n - 1]:g} s)" if n else \
            "before the first sample"
        return ClosedLoopAborted(f"closed loop stopped {rows}: {exc}", self, exc)


class CoreIO:
    """I/O strategy of the in-process loop: the core plant and controller themselves.

    A controller with an input polynomial (``hold_order`` > 0: parabolic, n_w = 0,
    see ``Controller.control_hold``) hands the plant u_k and its
    derivatives over the sample period ``dt``, as FMI 2 input derivatives would; the
    recorded u_k is the value at t_k.
    """

    def __init__(self, plant, controller, M: int, dt: float | None = None):
        self.plant, self.controller, self.M = plant, controller, int(M)
        self.estimates = None
        # the Controller contract (hold_order, estimates); an object offering control()
        # only (a user's wrapper, OutputFeedbackRegulator) holds u and has no estimates
        self._hold = getattr(controller, "hold_order", 0) > 0
        self._estimates = getattr(controller, "estimates", lambda: None)
        if self._hold and dt is None:
            raise SbcontrolError("a controller with hold_order > 0 needs the sample period dt")
        self.dt, self._derivatives = dt, None

    def outputs(self) -> PlantOutputs:
        return self.plant.outputs(self.M)

    def control(self, t: float, out: PlantOutputs) -> np.ndarray:
        if self._hold:
            d = self.controller.control_hold(t, out.w, out.x, self.dt)
            self._derivatives = d[1:]
            return d[:1]
        u = np.asarray(self.controller.control(t, out.w, out.x), dtype=float)
        # an observer-based controller reports its estimates for the diagnostics
        self.estimates = self._estimates()
        return u

    def step(self, t: float, u, dt: float) -> None:
        if self._hold:
            self.plant.step(u, dt, self._derivatives)
        else:
            self.plant.step(u, dt)


def run_master(io, recorder: Recorder, dt: float) -> Recorder:
    """The master algorithm (module docstring) over ``recorder.times`` with ``io``.

    Raises :class:`ClosedLoopAborted` (keeping the recorded rows) when a call of ``io``
    raises :class:`SbcontrolError` mid-run.
    """
    times = recorder.times
    K = times.size - 1
    try:
        for k in range(K + 1):
            out = io.outputs()
            c0 = _time.perf_counter()
            u = io.control(times[k], out)
            recorder.controller_time += _time.perf_counter() - c0
            recorder.record(k, out, u, getattr(io, "estimates", None))
            if k < K:
                io.step(times[k], u, dt)
    except SbcontrolError as exc:        # keep what was computed (the caller reports it)
        raise recorder.aborted(exc) from exc
    return recorder


def with_hold_span(example, values, overrides, dt):
    """``values`` with the input polynomial's span ``hold_dt`` = the loop's sample period
    ``dt`` (examples with an input polynomial, see ``Controller.control_hold``);
    an explicit ``hold_dt`` in ``overrides`` that differs from ``dt`` is an error."""
    if "hold_dt" not in values:
        return values
    given = (overrides or {}).get("hold_dt")
    if given is not None and abs(float(given) - float(dt)) > 1e-12 * float(dt):
        raise SbcontrolError(f"hold_dt = {given!r} differs from the sample period dt = {dt!r}: "
                             f"the input polynomial spans one sample (leave hold_dt unset)")
    return dict(values, hold_dt=float(dt))


def run_closed_loop(example, t_end=None, dt=None, M=DEFAULT_M, params=None, progress=None):
    """Run the sampled closed loop of ``example`` in-process.

    Parameters
    ----------
    example : Example
    t_end, dt : float, optional
        Final time and sample period (s); default to the example's.
    M : int
        The controller sees the PDE at z_j = j/M, j = 0..M.
    params : dict, optional
        Parameter overrides (validated).
    progress : callable, optional
        ``progress(total, label)`` returns a bar with ``update(n)`` and ``close()``
        (the command line passes a tqdm factory; the core imports no UI library).

    Raises
    ------
    ClosedLoopAborted
        A plant or controller call raised :class:`SbcontrolError` mid-run; its
        ``result`` holds the rows recorded before.
    """
    t_end = example.t_end if t_end is None else t_end
    dt = example.dt if dt is None else dt
    K = sample_count(t_end, dt)
    values = with_hold_span(example, example.resolve_parameters(params), params, dt)
    settings = {"t_end": float(t_end), "dt": float(dt), "M": int(M), "params": values,
                "mode": "in-process"}
    io = CoreIO(example.make_plant(values), example.make_controller(values, M), M, dt)
    try:
        rec = run_master(io, Recorder(example, values, K, dt, progress), dt)
    except ClosedLoopAborted as exc:
        exc.settings = settings
        raise
    return rec.result(settings)
