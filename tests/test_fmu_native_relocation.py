"""FMUs that leave the build machine (issue 17, item 7): the native binary finds its
interpreter at instantiate -- the running one; else $SBCONTROL_PYTHON; else the one
that built it if it still exists; else python3 on PATH -- asks it for its libpython,
home and site directories and checks the slave's dependencies at the build's versions.

Test: build the FMUs with the Python of a virtual environment A, remove A, then run
them from the native C host (no Python in the process, only PATH set): with a second
environment B on PATH they run and give the in-process numbers; with only a Python
lacking the dependencies on PATH, and with no Python at all, fmi2Instantiate returns
NULL with one message naming what is missing (and the pip command)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from fmu_support import REAL, TESTS, example, has_example, tmpdir
from native_support import need_compiler

pytestmark = [pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet"),
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux only")]

STEPS = 10


def _venv(where):
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip",
                    str(where)], check=True, timeout=300)
    return where / "bin" / "python"


def _python_without_numpy():
    """A python3 on the standard PATH that lacks numpy (the system one), or None."""
    for d in ("/usr/bin", "/bin"):
        exe = os.path.join(d, "python3")
        if os.access(exe, os.X_OK) and subprocess.run(
                [exe, "-c", "import numpy"], capture_output=True).returncode != 0:
            return d
    return None


@pytest.fixture(scope="module")
def relocated():
    """(host executable, config) of FMUs built by venv A's Python, A removed."""
    need_compiler()
    from fmus.native import find_compiler
    from host_support import write_host_config
    work = tmpdir()
    python_a = _venv(work / "venv_a")
    out = work / "fmus"
    env = {**os.environ, "PYTHONPATH": str(TESTS.parent)}
    r = subprocess.run([str(python_a), "-c",
                        "import sys; from fmus.build import build_example; "
                        f"print(build_example({REAL!r}, 30, {str(out)!r}))"],
                       capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    shutil.rmtree(work / "venv_a")                      # the build's interpreter is gone
    exe = work / "fmu_host"
    subprocess.run([find_compiler(), "-O2", "-o", str(exe), str(TESTS / "c_host" / "fmu_host.c"),
                    "-ldl", "-lpthread"], check=True)
    cfg = write_host_config(out / "csl2024_plant.fmu", out / "csl2024_controller.fmu",
                            work / "host", example(REAL).dt, STEPS,
                            libpy="/nonexistent/libpython.so")
    return exe, cfg, work


def _host(relocated, path):
    exe, cfg, work = relocated
    return subprocess.run([str(exe), "--native", str(cfg)], capture_output=True, text=True,
                          timeout=600, cwd=str(cfg.parent), env={"PATH": path})


def test_runs_with_another_environment_on_path(relocated):
    from sbcontrol_core.loop import run_closed_loop
    python_b = _venv(relocated[2] / "venv_b")
    r = _host(relocated, f"{python_b.parent}:/nonexistent")
    assert r.returncode == 0, r.stderr[-3000:]
    data = np.loadtxt(r.stdout.splitlines())
    ref = run_closed_loop(example(REAL), t_end=STEPS * example(REAL).dt)
    np.testing.assert_allclose(data[:, 1], ref.u[:, 0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(data[:, 2:4], ref.w, rtol=0, atol=1e-9)


def test_python_without_the_dependencies_is_null_with_the_pip_command(relocated):
    d = _python_without_numpy()
    if d is None:
        pytest.skip("no python3 without numpy on this machine")
    r = _host(relocated, d)
    assert r.returncode != 0 and "fmi2Instantiate failed" in r.stderr, r.stderr[-3000:]
    msgs = [line for line in r.stderr.splitlines() if "lacks the FMU's dependencies" in line]
    assert len(msgs) == 1, r.stderr[-3000:]        # one message, naming what and how
    assert "numpy>=" in msgs[0] and "-m pip install" in msgs[0] and "numba>=" in msgs[0]


def test_no_python_at_all_is_null_with_a_message(relocated):
    r = _host(relocated, "/nonexistent")
    assert r.returncode != 0 and "fmi2Instantiate failed" in r.stderr, r.stderr[-3000:]
    assert "no Python interpreter found" in r.stderr and "SBCONTROL_PYTHON" in r.stderr
