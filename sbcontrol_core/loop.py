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

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from .base import DEFAULT_M, PlantOutputs, SbcontrolError, check_positive
from .sampling import Sampling

__all__ = ["ClosedLoopResult", "ClosedLoopAborted", "ClosedLoopDiverged", "Recorder", "CoreIO",
           "run_master", "run_closed_loop", "sample_count", "with_hold_span", "PEAK_LIMIT",
           "GROWTH_FLOOR"]

# The loop stops as unstable at the first sample where its state size max(|w - w_r|, x_inf)
# exceeds PEAK_LIMIT times its value at t = 0 (at least GROWTH_FLOOR: rounding noise on a
# zero initial state is no divergence), or where w or x_inf is not finite.  The stable
# examples peak at <= 11.4x (parabolic-linear-neumann); csl2024 with k0 = -6 passes 100x
# at t = 1.2 s (u ~ 1e27 by t = 5 s without the stop).
PEAK_LIMIT = 100.0
GROWTH_FLOOR = 1e-9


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
    cpu_time : CPU s of the process over the loop (user + system, every thread: what a
        benchmark on a shared machine compares; the wall time also holds the waits)
    example : str
        Name of the example.
    settings : dict
        Run settings (``t_end``, ``dt``, ``M``, ``params``, ``plant_params``, ``mode``).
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
    cpu_time: float = float("nan")

    def columns(self):
        """Ordered result columns: name -> (K+1,) array (the CSV layout).

        Returns
        -------
        dict
            ``time``, ``u`` (``u[i]`` for n_u > 1), ``w[1]``..``w[n_w]``, ``x_inf``, then
            the diagnostics in their order.
        """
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
    """Number K of sample periods; t_end must be an integer multiple of dt.

    Parameters
    ----------
    t_end, dt : float
        Final time and sample period (s), > 0.

    Returns
    -------
    int
        K = t_end / dt >= 1.

    Raises
    ------
    SbcontrolError
        ``t_end`` or ``dt`` not positive, or ``t_end`` no integer multiple of ``dt``
        (relative tolerance 1e-9).

    Examples
    --------
    >>> sample_count(5.0, 1e-3)
    5000
    """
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

    Parameters
    ----------
    message : str
    recorder : Recorder
    cause : SbcontrolError or None
        None for :class:`ClosedLoopDiverged` (no call failed).
    """

    def __init__(self, message, recorder, cause):
        super().__init__(message)
        self.recorder, self.cause, self.settings = recorder, cause, {}

    @property
    def result(self):
        """:class:`ClosedLoopResult` of the rows recorded before the failing call."""
        return self.recorder.result(self.settings)


class ClosedLoopDiverged(ClosedLoopAborted):
    """The closed loop left its bound (see :data:`PEAK_LIMIT`): stopped at that sample,
    which is the last recorded row; the message names the signal and the time.

    Parameters
    ----------
    message : str
    recorder : Recorder
        Its last row is the one beyond the bound.
    cause : None
    """


class Recorder:
    """Collects the rows of the master algorithm (shared by the in-process and FMU loops).

    Row k = (t_k, u_k, w(t_k), x_inf(t_k), diagnostics(t_k), x samples), see the
    module docstring.

    Parameters
    ----------
    example : Example
        Gives ``diagnostic_names``, ``diagnostics`` and (optional) ``w_reference``.
    values : dict
        Resolved parameters, handed to the diagnostics.
    K : int
        Number of sample periods: rows at t_k = k dt, k = 0..K.
    dt : float
        Sample period (s).
    progress : callable, optional
        ``progress(total, label)`` returns a bar with ``update(n)`` and ``close()``.
    label : str, optional
        Label of the bar (default: the example's name).
    """

    def __init__(self, example, values, K, dt, progress=None, label=None):
        self.example, self.values = example, values
        self.times = np.arange(K + 1) * dt
        self.u, self.w, self.x_inf, self.x = [], [], [], []
        self.diag = {name: [] for name in example.diagnostic_names}
        self.controller_time = 0.0
        self._w_ref = example.w_reference(values) if example.w_reference is not None else None
        self._size0 = None
        # progress: factory (total, label) -> object with update(n) and close(), e.g. tqdm
        self._bar = progress(K + 1, label or example.name) if progress else None
        self._wall0 = _time.perf_counter()
        self._cpu0 = _time.process_time()

    def record(self, k, out, u, estimates=None):
        """Store row k from the plant outputs ``out`` (dict of Plant.outputs) and u_k.

        ``estimates``: the controller's estimates (an observer-based controller's
        ``estimates()`` dict), handed to the example's diagnostics as the keyword
        ``estimates`` (so that they can be compared with the plant's true state).

        Parameters
        ----------
        k : int
            Row index (t_k = k dt).
        out : PlantOutputs or mapping
            Plant outputs at t_k (groups ``w``, ``x``, ``x_inf`` at least).
        u : (n_u,) array_like
            Input u_k.
        estimates : dict, optional

        Raises
        ------
        SbcontrolError
            The diagnostics returned a name not in ``example.diagnostic_names``.
        ClosedLoopDiverged
            w or x_inf is not finite, or max(|w - w_r|, x_inf) exceeds PEAK_LIMIT times
            its value at row 0 (at least GROWTH_FLOOR).
        """
        extra = {} if estimates is None else {"estimates": estimates}
        diag = self.example.diagnostics(self.times[k], out, u, self.values, **extra)
        self.u.append(u)
        self.w.append(out["w"])
        self.x_inf.append(out["x_inf"])
        self.x.append(out["x"])
        for name, value in diag.items():
            if name not in self.diag:
                raise SbcontrolError(f"diagnostics of {self.example.name!r} returned {name!r}, "
                                     f"not one of its diagnostic_names")
            self.diag[name].append(value)
        self._check_bound(k, u, out, diag)
        if self._bar is not None:
            self._bar.update(1)

    def _check_bound(self, k, u, out, diag):
        """Raise :class:`ClosedLoopDiverged` when row k is not finite or beyond the bound.

        Plain floats (the state is a few numbers): this runs at every sample."""
        t = self.times[k]
        w = np.asarray(out["w"], dtype=float).ravel().tolist()
        x_inf = abs(float(out["x_inf"]))
        ref = None
        if w and f"w_ref[{len(w)}]" in diag:
            ref = [float(diag[f"w_ref[{i + 1}]"]) for i in range(len(w))]
        elif self._w_ref is not None:
            ref = np.asarray(self._w_ref(float(t)), dtype=float).ravel().tolist()
        e = math.sqrt(sum((a - b) ** 2 for a, b in zip(w, ref)) if ref is not None
                      else sum(a * a for a in w))
        for name, v in (("w", e), ("x_inf", x_inf)):      # a bad u: the plant says so
            if not math.isfinite(v):
                raise ClosedLoopDiverged(f"closed loop unstable: {name} is not finite at "
                                         f"t = {t:g} s", self, None)
        size = max(e, x_inf)
        if self._size0 is None:
            self._size0 = size
            return
        if size > PEAK_LIMIT * max(self._size0, GROWTH_FLOOR):
            name = ("|w - w_r|" if ref is not None else "|w|") if e >= x_inf else "x_inf"
            raise ClosedLoopDiverged(
                f"closed loop unstable: {name} = {size:.3g} at t = {t:g} s is more than "
                f"{PEAK_LIMIT:g}x the initial max(|w{' - w_r' if ref is not None else ''}|, "
                f"x_inf) = {self._size0:.3g} (stopped there)", self, None)

    def result(self, settings):
        """The :class:`ClosedLoopResult` of the rows recorded so far (closes the bar).

        Parameters
        ----------
        settings : dict
            Stored as ``result.settings``.

        Returns
        -------
        ClosedLoopResult
            The complete rows only (a row cut by a Ctrl-C is dropped); a diagnostic that
            recorded nothing is left out.

        Raises
        ------
        SbcontrolError
            A diagnostic column lacks values in more than the last row.
        """
        wall = _time.perf_counter() - self._wall0
        cpu = _time.process_time() - self._cpu0
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        # a column the example leaves out for this configuration (e.g. the observer errors
        # e_wo, e_x under state feedback) is no column of the result: never a NaN column
        diag = {k: v for k, v in self.diag.items() if len(v)}
        # a Ctrl-C may land between the appends of one row: keep the complete rows
        rows = min(len(self.u), len(self.w), len(self.x_inf), len(self.x))
        short = [k for k, v in diag.items() if len(v) < rows - 1]
        if short:
            raise SbcontrolError(f"diagnostic columns {short} of {self.example.name!r} are "
                                 f"missing in some rows")
        n = min([rows] + [len(v) for v in diag.values()])
        return ClosedLoopResult(
            example=self.example.name, time=self.times[:n], u=np.array(self.u[:n]),
            w=np.array(self.w[:n]), x_inf=np.array(self.x_inf[:n], dtype=float),
            diagnostics={k: np.array(v[:n], dtype=float) for k, v in diag.items()},
            x=np.array(self.x[:n]), wall_time=wall,
            controller_time=self.controller_time / n if n else float("nan"), settings=settings,
            cpu_time=cpu)

    def aborted(self, exc):
        """:class:`ClosedLoopAborted` for ``exc``, keeping the rows recorded before it.

        Parameters
        ----------
        exc : SbcontrolError
            The error of the failing call.

        Returns
        -------
        ClosedLoopAborted
            Not raised here: the caller raises it.
        """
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

    Parameters
    ----------
    plant : Plant
    controller : Controller
        Or any object with ``control(t, w, x)``.
    M : int
        Sample count of the measurements (z_j = j/M).
    dt : float, optional
        Sample period (s); required when ``controller.hold_order > 0``.

    Raises
    ------
    SbcontrolError
        ``hold_order > 0`` and no ``dt``.
    """

    def __init__(self, plant, controller, M: int, dt: float | None = None):
        self.plant, self.controller, self.M = plant, controller, int(M)
        self.estimates = None
        # the Controller contract (hold_order, estimates); an object offering control()
        # only (a user's wrapper) holds u and has no estimates
        self._hold = getattr(controller, "hold_order", 0) > 0
        self._estimates = getattr(controller, "estimates", lambda: None)
        if self._hold and dt is None:
            raise SbcontrolError("a controller with hold_order > 0 needs the sample period dt")
        self.dt, self._derivatives = dt, None

    def outputs(self) -> PlantOutputs:
        """The plant's outputs at its current time, sampled with ``M``.

        Returns
        -------
        PlantOutputs
        """
        return self.plant.outputs(self.M)

    def control(self, t: float, out: PlantOutputs) -> np.ndarray:
        """u_k of the controller for the outputs ``out`` at ``t``.

        Parameters
        ----------
        t : float
            Sample instant (s).
        out : PlantOutputs

        Returns
        -------
        (n_u,) float ndarray
            With an input polynomial its value at t_k (the derivatives are kept for
            :meth:`step`); otherwise ``estimates`` is updated from the controller.
        """
        if self._hold:
            d = self.controller.control_hold(t, out.w, out.x, self.dt)
            self._derivatives = d[1:]
            return d[:1]
        u = np.asarray(self.controller.control(t, out.w, out.x), dtype=float)
        # an observer-based controller reports its estimates for the diagnostics
        self.estimates = self._estimates()
        return u

    def step(self, t: float, u, dt: float) -> None:
        """Advance the plant over [t, t + dt] with u (and the derivatives of the last
        :meth:`control` when the controller has an input polynomial).

        Parameters
        ----------
        t : float
            Start of the step (s); unused in-process.
        u : (n_u,) array_like
        dt : float
            Step (s).
        """
        if self._hold:
            self.plant.step(u, dt, self._derivatives)
        else:
            self.plant.step(u, dt)


def run_master(io, recorder: Recorder, dt: float) -> Recorder:
    """The master algorithm (module docstring) over ``recorder.times`` with ``io``.

    Raises :class:`ClosedLoopAborted` (keeping the recorded rows) when a call of ``io``
    raises :class:`SbcontrolError` mid-run, :class:`ClosedLoopDiverged` at the first
    sample beyond the bound; a KeyboardInterrupt leaves with the recorder attached
    (``exc.recorder``), so that the caller can keep the rows.

    Parameters
    ----------
    io : CoreIO or FMU strategy
        Offers ``outputs()``, ``control(t, out)``, ``step(t, u, dt)`` (and optionally
        ``estimates``).
    recorder : Recorder
        Gives the sample instants and receives the rows.
    dt : float
        Sample period (s).

    Returns
    -------
    Recorder
        ``recorder``, with all K + 1 rows.

    Raises
    ------
    ClosedLoopAborted
        A call of ``io`` raised :class:`SbcontrolError`.
    ClosedLoopDiverged
        A row is not finite or beyond the bound.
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
    except ClosedLoopAborted:
        raise
    except SbcontrolError as exc:        # keep what was computed (the caller reports it)
        raise recorder.aborted(exc) from exc
    except KeyboardInterrupt as exc:     # Ctrl-C: the caller keeps the rows recorded so far
        exc.recorder = recorder
        raise
    return recorder


def with_hold_span(example, values, overrides, dt):
    """``values`` with every internal step the sample time ``dt`` owns derived from it
    (:meth:`Sampling.apply <sbcontrol_core.sampling.Sampling.apply>`: the predictor step,
    the observer step, the plant resolution, the input polynomial's span ``hold_dt``); a
    step set explicitly in ``overrides`` is checked against its rule (an ``hold_dt`` that
    differs from dt, an observer step that is no multiple of it: :class:`SbcontrolError`
    with the reason).

    Parameters
    ----------
    example : Example
    values : dict
        Resolved parameters.
    overrides : dict or None
        Parameters the user set.
    dt : float
        Sample time (s).

    Returns
    -------
    dict

    Raises
    ------
    SbcontrolError
        ``dt`` not positive or an explicit step breaking its rule.
    """
    return Sampling(dt).apply(example, values, overrides)


def run_closed_loop(example, t_end=None, dt=None, M=DEFAULT_M, params=None, progress=None,
                    plant_params=None):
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
    plant_params : dict, optional
        Overrides of physical (or plant-only) parameters for the plant alone: the
        controller and the diagnostics keep ``params`` (model error, see
        :func:`~sbcontrol_core.examples.plant_parameters`); ``settings["plant_params"]``
        records the plant's values.

    Returns
    -------
    ClosedLoopResult
        K + 1 = t_end / dt + 1 rows.

    Raises
    ------
    SbcontrolError
        Bad ``t_end``, ``dt``, ``M`` or parameters (before the run).
    ClosedLoopAborted
        A plant or controller call raised :class:`SbcontrolError` mid-run; its
        ``result`` holds the rows recorded before.
    ClosedLoopDiverged
        The loop left its bound (see :data:`PEAK_LIMIT`); a subclass of
        :class:`ClosedLoopAborted`.

    Examples
    --------
    >>> from sbcontrol_core.examples import get_example
    >>> res = run_closed_loop(get_example("parabolic-linear"), t_end=0.003, dt=1e-3, M=20)
    >>> res.time.shape, res.u.shape, res.w.shape, res.x.shape
    ((4,), (4, 1), (4, 2), (4, 1, 21))
    """
    t_end = example.t_end if t_end is None else t_end
    dt = example.dt if dt is None else dt
    K = sample_count(t_end, dt)
    values = with_hold_span(example, example.resolve_parameters(params), params, dt)
    plant_values = example.plant_parameters(values, plant_params)
    settings = {"t_end": float(t_end), "dt": float(dt), "M": int(M), "params": values,
                "plant_params": plant_values, "mode": "in-process"}
    io = CoreIO(example.make_plant(plant_values), example.make_controller(values, M), M, dt)
    try:
        rec = run_master(io, Recorder(example, values, K, dt, progress), dt)
    except ClosedLoopAborted as exc:
        exc.settings = settings
        raise
    return rec.result(settings)
