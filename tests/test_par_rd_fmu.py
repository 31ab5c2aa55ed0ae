"""n_w = 0 through the FMUs: FMI 2 (pythonfmu) and FMI 3 (pythonfmu3) plant/controller
of the pure reaction-diffusion examples agree with the in-process loop and validate."""
from __future__ import annotations

import numpy as np
import pytest

from fmu_support import fmu_exit_guard  # noqa: F401 (session fixture)
from fmu_support import Instance3, build_kwargs, built, built3, example, fmu_dir


@pytest.mark.parametrize("name", ["rd-dirichlet", "thesis-rd", "csl2024-tracking"])
def test_fmi2_loop_agrees_with_in_process(name):
    """n_w = 0 examples and the PDE-ODE tracking example (κ(t, w) inside the FMU)."""
    from fmpy.validation import validate_fmu

    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.loop import run_closed_loop
    ex = example(name)
    built(name, 30)
    ref = run_closed_loop(ex, t_end=0.1, M=30)
    res = run_fmu_closed_loop(ex, t_end=0.1, M=30, fmu_dir=fmu_dir(name, 30),
                              **build_kwargs(name))
    a, b = ref.columns(), res.columns()
    assert list(a) == list(b) and ("w[1]" in a) == (name == "csl2024-tracking")
    assert max(float(np.max(np.abs(a[k] - b[k]))) for k in a) <= 1e-9
    for role, path in built(name, 30).items():
        assert validate_fmu(str(path)) == [], role


def test_no_ode_fmi3_loop_agrees_with_in_process():
    pytest.importorskip("pythonfmu3", reason="pythonfmu3 not installable here")
    from fmpy.validation import validate_fmu

    from sbcontrol_core.loop import run_closed_loop
    name = "rd-dirichlet"
    ex = example(name)
    paths = built3(name, 30)
    for kind, path in paths.items():
        assert validate_fmu(str(path)) == [], kind
    K = 40
    ref = run_closed_loop(ex, t_end=K * ex.dt, M=30)
    p, c = Instance3(paths["plant_cs"], "p3"), Instance3(paths["controller_cs"], "c3")
    try:
        us = []
        for k in range(K + 1):
            c.set("x", p.get("x"))
            u = c.get("u")
            us.append(u[0])
            if k < K:
                p.set("u", u)
                p.fmu.doStep(k * ex.dt, ex.dt)
                c.fmu.doStep(k * ex.dt, ex.dt)
        np.testing.assert_allclose(np.array(us), ref.u[:, 0], rtol=0, atol=1e-9)
    finally:
        p.close()
        c.close()
