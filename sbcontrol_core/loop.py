"""In-process sampled closed loop (zero-order hold).

Master algorithm (the FMU orchestration in ``cosim.py`` follows it exactly):
at every sample instant t_k = k * dt, k = 0..K,

1. read the plant outputs at t_k,
2. evaluate the controller on them: u_k = control(t_k, w(t_k), x(., t_k)),
3. record row k = (t_k, u_k, w(t_k), x_inf(t_k), diagnostics(t_k)),
4. if k < K, advance the plant over [t_k, t_k + dt] with u_k held.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from .base import SbcontrolError, check_positive
from .examples import resolve_parameters

__all__ = ["ClosedLoopResult", "run_closed_loop", "sample_count"]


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


def run_closed_loop(example, t_end=None, dt=None, M=30, params=None, progress=False):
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
    progress : bool
        Show a progress bar (stderr).
    """
    t_end = example.t_end if t_end is None else t_end
    dt = example.dt if dt is None else dt
    K = sample_count(t_end, dt)
    values = resolve_parameters(example, params)
    plant = example.make_plant(values)
    controller = example.make_controller(values, M)
    rows_u, rows_w, rows_xinf, rows_x = [], [], [], []
    diag = {name: [] for name in example.diagnostic_names}
    times = np.arange(K + 1) * dt
    ctrl_time = 0.0
    bar = _progress(K + 1, example.name) if progress else None
    wall0 = _time.perf_counter()
    for k in range(K + 1):
        out = plant.outputs(M)
        c0 = _time.perf_counter()
        u = np.asarray(controller.control(times[k], out["w"], out["x"]), dtype=float)
        ctrl_time += _time.perf_counter() - c0
        rows_u.append(u)
        rows_w.append(out["w"])
        rows_xinf.append(out["x_inf"])
        rows_x.append(out["x"])
        for name, value in example.diagnostics(times[k], out, u, values).items():
            diag[name].append(value)
        if k < K:
            plant.step(u, dt)
        if bar is not None:
            bar.update(1)
    wall = _time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    return ClosedLoopResult(
        example=example.name, time=times, u=np.array(rows_u), w=np.array(rows_w),
        x_inf=np.array(rows_xinf, dtype=float),
        diagnostics={k: np.array(v, dtype=float) for k, v in diag.items()},
        x=np.array(rows_x), wall_time=wall, controller_time=ctrl_time / (K + 1),
        settings={"t_end": float(t_end), "dt": float(dt), "M": int(M), "params": values,
                  "mode": "in-process"})


def _progress(total, name):
    from tqdm import tqdm
    return tqdm(total=total, desc=name, unit="sample", delay=2.0, leave=False)
