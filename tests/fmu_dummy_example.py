"""A small linear PDE-ODE example for testing the FMU infrastructure alone.

Heat equation x_t = x_zz on (0, 1), x_z(0, t) = 0, x(1, t) = u(t), finite
differences on N nodes, implicit Euler; ODE w' = A w + b x(0, t).
Controller: u = -k0 * w[1] - k1 * mean_j x(z_j).  Not a paper example; it only
honours the Plant/Controller contracts (vector, integer and plant/controller
parameters included) so that the FMU adapters are tested without the core.
"""
from __future__ import annotations

import numpy as np

from sbcontrol_core.base import (Controller, ContinuousStatePlant, Plant, PlantOutputs, SbcontrolError,
                                 as_finite_vector, check_positive)
from sbcontrol_core.examples import Example, Parameter, register

A = np.array([[-1.0, 1.0], [0.0, -2.0]])
B = np.array([0.0, 1.0])


class DummyPlant(Plant, ContinuousStatePlant):
    _state_attrs = ("t", "w", "xs", "n_steps")

    def __init__(self, w0, x0, N):
        self.n_u, self.n_w, self.n_x, self.n_y = 1, 2, 1, 1
        self.N = int(N)
        if self.N < 3:
            raise SbcontrolError("N must be >= 3")
        self.zgrid = np.linspace(0.0, 1.0, self.N)
        self._w0 = np.array(w0, dtype=float)
        self._x0 = float(x0) * np.cos(0.5 * np.pi * self.zgrid)
        self._cache = {}
        self.reset()

    def reset(self):
        self.t = 0.0
        self.w = self._w0.copy()
        self.xs = self._x0.copy()
        self.n_steps = 0

    def _matrix(self, dt):
        if dt not in self._cache:
            h = 1.0 / (self.N - 1)
            n = self.N
            L = np.zeros((n, n))
            for i in range(1, n - 1):
                L[i, i - 1:i + 2] = [1.0, -2.0, 1.0]
            L[0, 0], L[0, 1] = -2.0, 2.0          # Neumann ghost node
            L /= h * h
            Mat = np.eye(n) - dt * L
            Mat[-1, :] = 0.0
            Mat[-1, -1] = 1.0                     # Dirichlet x(1) = u
            self._cache[dt] = np.linalg.inv(Mat)
        return self._cache[dt]

    POISON = 12345.0     # input that makes step() fail like a core bug (FMU error tests)

    def step(self, u, dt):
        u = as_finite_vector("u", u, 1)
        dt = check_positive("dt", dt)
        if u[0] == self.POISON:
            raise RuntimeError("simulated internal failure of the core")
        rhs = self.xs.copy()
        rhs[-1] = u[0]
        self.xs = self._matrix(dt) @ rhs
        # implicit Euler for the ODE driven by the new x(0)
        self.w = np.linalg.solve(np.eye(2) - dt * A, self.w + dt * B * self.xs[0])
        self.t += dt
        self.n_steps += 1

    # continuous view for the FMI 3 model-exchange FMU (sbcontrol_core.base.ContinuousStatePlant)
    def continuous_state(self):
        return np.concatenate([self.w, self.xs[:-1]])

    def set_continuous_state(self, s, u):
        s = np.asarray(s, dtype=float)
        self.w = s[:2].copy()
        self.xs = np.append(s[2:], float(np.ravel(u)[0]))

    def state_derivative(self, u):
        h = 1.0 / (self.N - 1)
        x = np.append(self.xs[:-1], float(np.ravel(u)[0]))
        dx = np.empty(self.N - 1)
        dx[0] = 2.0 * (x[1] - x[0]) / h ** 2
        dx[1:] = (x[:-2] - 2.0 * x[1:-1] + x[2:]) / h ** 2
        return np.concatenate([A @ self.w + B * x[0], dx])

    def outputs(self, M):
        z = np.arange(M + 1) / M
        x = np.interp(z, self.zgrid, self.xs)[None, :]
        return PlantOutputs(w=self.w.copy(), x=x, y=np.array([self.xs[0]]),
                            x_inf=float(np.max(np.abs(self.xs))))


class DummyController(Controller):
    _state_attrs = ("n_calls",)

    def __init__(self, k0, k1, M):
        self.M, self.n_u = int(M), 1
        self.k0, self.k1 = float(k0), float(k1)
        self.n_calls = 0

    def control(self, t, w, x):
        w = as_finite_vector("w", w, 2)
        x = np.asarray(x, dtype=float).reshape(1, self.M + 1)
        if not np.all(np.isfinite(x)):
            raise SbcontrolError("x contains non-finite values")
        self.n_calls += 1
        return np.array([-self.k0 * w[0] - self.k1 * float(np.mean(x))])

    def reset(self):
        self.n_calls = 0


def _diagnostics(t, out, u, params):
    return {"varpi": float(out["w"][0] - out["y"][0])}


EXAMPLE = register(Example(
    name="fmu-dummy",
    description="linear heat equation + 2-state ODE (FMU infrastructure test only)",
    parameters=(
        Parameter("w0", (1.0, -0.5), "initial ODE state w(0)", "1", "plant", lower=-10,
                  upper=10),
        Parameter("x0", 0.8, "amplitude of x(z, 0) = x0 cos(pi z / 2)", "K", "plant",
                  lower=-10, upper=10),
        Parameter("N", 21, "finite-difference nodes of the plant", "1", "plant", lower=3,
                  upper=2000, integer=True),
        Parameter("k0", 1.5, "gain on w[1]", "1/s", "controller", lower=-100, upper=100),
        Parameter("k1", 0.5, "gain on the mean of x", "1", "controller", lower=-100,
                  upper=100),
    ),
    make_plant=lambda p: DummyPlant(p["w0"], p["x0"], p["N"]),
    make_controller=lambda p, M: DummyController(p["k0"], p["k1"], M),
    diagnostics=_diagnostics,
    diagnostic_names=("varpi",),
    t_end=1.0,
    dt=0.01,
    units={"u": "K", "x": "K", "y": "K/m", "x_inf": "K"},
))
