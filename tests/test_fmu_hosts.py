"""The FMUs in hosts we did not write: a native C master, libcosim, an FMU container."""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile

import numpy as np
import pytest

from fmu_support import REAL, TESTS, built, example, fmu_dir, has_example, host_unzipped, tmpdir

pytestmark = pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet")
K_STEPS = 50


def _reference(t_end):
    from sbcontrol_core.loop import run_closed_loop
    return run_closed_loop(example(REAL), t_end=t_end)


def test_native_c_host_closes_the_loop():
    from host_support import host_environment, libpython, write_host_config
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or libpython() is None:
        pytest.skip("needs a C compiler and a shared libpython")
    work = tmpdir()
    exe = work / "fmu_host"
    subprocess.run([cc, "-O2", "-o", str(exe), str(TESTS / "c_host" / "fmu_host.c"), "-ldl"],
                   check=True)
    paths = built(REAL, 30)
    dt = example(REAL).dt
    cfg = write_host_config(paths["plant"], paths["controller"], work, dt, K_STEPS,
                            unzipped=host_unzipped)
    out = subprocess.run([str(exe), str(cfg)], capture_output=True, text=True,
                         env={**os.environ, **host_environment()}, cwd=str(work), timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    data = np.loadtxt(out.stdout.splitlines())
    ref = _reference(K_STEPS * dt)
    assert data.shape[0] == K_STEPS + 1 and data.shape[1] > 4
    np.testing.assert_allclose(data[:, 0], ref.time, atol=1e-12)
    # another process, another BLAS/alignment: the t = 0 series cancellation of the
    # csl2024 controller amplifies last-bit differences to ~1e-9 in u
    np.testing.assert_allclose(data[:, 1], ref.u[:, 0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(data[:, 2:4], ref.w, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------- libcosim
def _libcosim():
    try:
        import libcosimpy.CosimExecution  # noqa: F401
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    except Exception as exc:   # pragma: no cover - CI installs it (extra "hosts")
        pytest.skip(f"libcosimpy not installable here: {exc}")
    log_output_level(CosimLogLevel.WARNING)


def _cosim_run(execution, slaves, names, t_end, dt):
    from libcosimpy.CosimObserver import CosimObserver
    obs = CosimObserver.create_last_value()
    assert execution.add_observer(observer=obs)
    n = int(round(t_end / dt))
    rows = []
    for _ in range(n):
        assert execution.step()
        rows.append([obs.last_real_values(slave_index=slaves[r], variable_references=[vr])[0]
                     for r, vr in names])
    return np.array(rows)


def test_libcosim_runs_the_closed_loop_from_explicit_connections():
    _libcosim()
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    paths = built(REAL, 30)
    dt = example(REAL).dt
    md = {r: read_model_description(str(p)) for r, p in paths.items()}
    vr = {r: {v.name: v.valueReference for v in m.modelVariables} for r, m in md.items()}
    execution = CosimExecution.from_step_size(step_size=int(round(dt * 1e9)))
    slaves = {}
    for role in ("plant", "controller"):
        slave = CosimLocalSlave(fmu_path=str(paths[role]), instance_name=role)
        slaves[role] = execution.add_local_slave(local_slave=slave)
        assert slaves[role] >= 0
    for name in [v.name for v in md["controller"].modelVariables if v.causality == "input"]:
        assert execution.connect_real_variables(slaves["plant"], vr["plant"][name],
                                                slaves["controller"], vr["controller"][name]) == 0
    assert execution.connect_real_variables(slaves["controller"], vr["controller"]["u"],
                                            slaves["plant"], vr["plant"]["u"]) == 0
    t_end = 0.2
    got = _cosim_run(execution, slaves, [("plant", vr["plant"]["w[1]"]),
                                         ("plant", vr["plant"]["w[2]"]),
                                         ("controller", vr["controller"]["u"])], t_end, dt)
    ref = _reference(t_end)
    # libcosim's fixed-step algorithm is a Jacobi master (u lags one step)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got[:, 0], ref.w[1:, 0], atol=5e-3)
    np.testing.assert_allclose(got[:, 1], ref.w[1:, 1], atol=5e-3)
    _compare_with_fmpy_ssp(got, t_end, dt)


def _compare_with_fmpy_ssp(got, t_end, dt):
    """Same Jacobi scheme as fmpy.ssp -> the two third-party runs agree closely."""
    from fmpy.ssp.simulation import simulate_ssp

    from sbcontrol.cosim import ssp_parameter_set, write_ssp
    from sbcontrol_core.examples import resolve_parameters
    ex = example(REAL)
    path = write_ssp(ex, tmpdir() / "cl.ssp", M=30, fmu_dir=fmu_dir(REAL, 30))
    res = simulate_ssp(str(path), stop_time=t_end, step_size=dt,
                       parameter_set=ssp_parameter_set(ex, resolve_parameters(ex)))
    np.testing.assert_allclose(got[:, 0], res["plant.w[1]"][:len(got)], atol=2e-3)


def test_libcosim_runs_our_ssp_file():
    """libcosim applies the SSP's ParameterBindings (.ssv): a non-default w0."""
    _libcosim()
    from libcosimpy.CosimExecution import CosimExecution

    from sbcontrol.cosim import write_ssp
    from sbcontrol_core.loop import run_closed_loop
    ex = example(REAL)
    built(REAL, 30)
    work = tmpdir()
    params = {"w0": (0.5, -0.25)}
    path = write_ssp(ex, work / "closed_loop.ssp", M=30, params=params,
                     fmu_dir=fmu_dir(REAL, 30))
    unpacked = work / "ssp"
    with zipfile.ZipFile(path) as z:
        z.extractall(unpacked)
    execution = CosimExecution.from_ssp_file(ssp_path=str(unpacked),
                                             step_size=int(round(ex.dt * 1e9)))
    infos = {s.name.decode(): s.index for s in execution.slave_infos()}
    assert set(infos) == {"plant", "controller"}
    from fmpy import read_model_description
    vr = {v.name: v.valueReference
          for v in read_model_description(str(fmu_dir(REAL, 30) / "csl2024_plant.fmu")).modelVariables}
    t_end = 0.2
    got = _cosim_run(execution, infos, [("plant", vr["w[1]"]), ("plant", vr["w[2]"])], t_end, ex.dt)
    ref = run_closed_loop(ex, t_end=t_end, params=params)
    assert abs(ref.w[0, 0] - 0.5) < 1e-12 and abs(got[0, 0] - 0.5) < 5e-3
    np.testing.assert_allclose(got[:, 0], ref.w[1:, 0], atol=5e-3)
    np.testing.assert_allclose(got[:, 1], ref.w[1:, 1], atol=5e-3)


# ------------------------------------------------------------------- FMU container
def test_fmu_container_of_plant_and_controller_runs_in_fmpy():
    try:
        from fmu_manipulation_toolbox.assembly import Assembly  # noqa: F401
    except Exception as exc:   # pragma: no cover - CI installs it (extra "hosts")
        pytest.skip(f"fmu-manipulation-toolbox not installable here: {exc}")
    from host_support import build_container
    paths = built(REAL, 30)
    ex = example(REAL)
    container = build_container(paths, tmpdir() / "csl2024_closed_loop.fmu", step_size=ex.dt)
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu
    # the toolbox's own modelDescription lists its exact outputs as InitialUnknowns
    # (fmpy validate flags that one point; it is the container's, not ours)
    problems = validate_fmu(str(container))
    assert all("InitialUnknowns" in p for p in problems), problems
    t_end = 0.2
    res = simulate_fmu(str(container), stop_time=t_end, step_size=ex.dt, output_interval=ex.dt,
                       output=["w[1]", "w[2]", "u"])
    ref = _reference(t_end)
    assert np.all(np.isfinite(res["w[1]"]))
    np.testing.assert_allclose(res["w[1]"], ref.w[:len(res), 0], atol=5e-3)
