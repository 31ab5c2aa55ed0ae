"""The house rules of the layout: imports point one way (sbcontrol -> fmus -> core),
the core imports no FMI/UI library, an FMU bundles only what runs inside it, and
the FMU staleness hash covers exactly that."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fmu_support import REAL, built

ROOT = Path(__file__).resolve().parent.parent

_BLOCKER = """
import importlib.abc, sys
BLOCKED = {blocked!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError('blocked import of ' + name)
sys.meta_path.insert(0, Block())
"""


def _run(code, blocked, cwd=ROOT, extra_path=None):
    script = _BLOCKER.format(blocked=list(blocked)) + code
    env = None
    if extra_path is not None:
        import os
        env = {**os.environ, "PYTHONPATH": str(extra_path)}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=str(cwd), timeout=600, env=env)


def test_core_imports_no_fmi_or_ui_library_and_nothing_above_it():
    """Every module of sbcontrol_core imports with fmpy, pythonfmu, pythonfmu3,
    matplotlib, tqdm - and the packages fmus and sbcontrol - unimportable; every
    registered example builds its plant and controller and closes a short loop."""
    code = """
import pkgutil, importlib, sbcontrol_core
for m in pkgutil.walk_packages(sbcontrol_core.__path__, 'sbcontrol_core.'):
    importlib.import_module(m.name)
from sbcontrol_core.examples import example_names, get_example
from sbcontrol_core.loop import run_closed_loop
for name in example_names():
    ex = get_example(name)
    res = run_closed_loop(ex, t_end=2 * ex.dt, M=20)
    assert res.u.shape[0] == 3, name
print('OK', sorted(example_names()))
"""
    out = _run(code, ["fmpy", "pythonfmu", "pythonfmu3", "matplotlib", "tqdm", "fmus",
                      "sbcontrol"])
    assert out.returncode == 0 and "OK" in out.stdout, out.stdout[-3000:] + out.stderr[-3000:]


def test_fmus_package_does_not_import_the_application():
    code = """
import fmus.binding, fmus.naming, fmus.build, fmus.adapter, fmus.adapter3
print('OK')
"""
    out = _run(code, ["sbcontrol", "matplotlib", "tqdm"])
    assert out.returncode == 0 and "OK" in out.stdout, out.stdout[-3000:] + out.stderr[-3000:]


def test_fmu_bundles_only_runtime_files():
    """resources/ holds the slave module, sbcontrol_core, and fmus' __init__, binding
    and the FMI 2 adapter - no CLI, results, cosim, hosts, builder or naming."""
    from fmus.build import runtime_files
    paths = built(REAL, 30)
    expected = {str(Path("resources") / rel) for _, rel in runtime_files(2)}
    for role, path in paths.items():
        with zipfile.ZipFile(path) as z:
            py = {n for n in z.namelist() if n.startswith("resources/") and n.endswith(".py")}
        ours = {n for n in py if n.startswith(("resources/sbcontrol_core/", "resources/fmus/",
                                               "resources/sbcontrol/"))}
        assert ours == expected, (role, sorted(ours ^ expected))
        slave = py - ours
        assert len([n for n in slave if n.count("/") == 1]) == 1, sorted(slave)
        assert not any(n.startswith("resources/sbcontrol/") for n in py)


def test_editing_the_application_does_not_make_fmus_stale(tmp_path):
    """The staleness hash changes with a runtime file (the core) and not with the CLI,
    the SSP writer or the builder's naming module."""
    tree = tmp_path / "tree"
    for pkg in ("sbcontrol_core", "fmus", "sbcontrol"):
        shutil.copytree(ROOT / pkg, tree / pkg, ignore=shutil.ignore_patterns("__pycache__",
                                                                             "build"))
    code = "from fmus.build import source_hash; print(source_hash())"

    def digest():
        out = _run(code, [], cwd=tmp_path, extra_path=tree)
        assert out.returncode == 0, out.stderr[-2000:]
        return out.stdout.strip()

    h0 = digest()
    for rel in ("sbcontrol/cli.py", "sbcontrol/cosim.py", "fmus/naming.py"):
        with open(tree / rel, "a") as fh:
            fh.write("\n# edited\n")
        assert digest() == h0, rel
    with open(tree / "sbcontrol_core" / "loop.py", "a") as fh:
        fh.write("\n# edited\n")
    assert digest() != h0


def test_build_info_records_the_hash_of_what_was_bundled():
    from fmus.build import source_hash
    paths = built(REAL, 30)
    info = json.loads((paths["plant"].parent / "build_info.json").read_text())
    assert info[REAL]["source_hash"] == source_hash()


def test_example_defaults_live_only_in_their_parameters():
    """No example reads a parameter with a fallback default of its own
    (``params.get("kernel_N", 100)``): the Parameter objects are the one place a default
    lives, so changing it there changes every plant, controller and FMU."""
    import ast

    from sbcontrol_core.examples import example_names, get_example
    names = {p.name for n in example_names() for p in get_example(n).parameters}
    offenders = []
    for path in sorted((ROOT / "sbcontrol_core" / "examples").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "get" and len(node.args) == 2
                    and isinstance(node.args[0], ast.Constant) and node.args[0].value in names):
                offenders.append(f"{path.name}:{node.lineno} {node.args[0].value}")
    assert not offenders, offenders
    # partial parameter sets still work: the entry points fill in the defaults
    import sbcontrol_core.examples.automatica2023_regulation as R
    assert R.make_plant({"plant_h": 1e-3}).h == 1e-3
    assert R.make_plant({}).h == R.EXAMPLE.parameter("plant_h").default


def test_every_system_offers_the_system_protocol():
    """make_system of every registered example returns a System (sizes and one label per
    PDE component, distinct); the figures take their component symbols from it."""
    from sbcontrol_core.base import System
    from sbcontrol_core.examples import example_names, get_example, resolve_parameters
    seen = 0
    for name in example_names():
        ex = get_example(name)
        if ex.make_system is None:
            continue
        s = ex.make_system(resolve_parameters(ex))
        assert isinstance(s, System), name
        assert len(s.x_labels) == s.n_x and len(set(s.x_labels)) == s.n_x, (name, s.x_labels)
        seen += 1
    assert seen >= 10
    hyp = get_example("automatica2023").make_system({})
    assert hyp.x_labels == ("x_{-,1}", "x_{-,2}", "x_{+,1}", "x_{+,2}")
