"""FMU workflow of the command line (issue 10, item 8): build_fmu.py --out ROOT, sbcontrol
run --fmu --fmu-dir, the build notice, the FMU timing's name, the README's fmpy master."""
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_support import REAL, built, fmu_dir, has_example, tmpdir

pytestmark = pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet")

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "docs" / "fmus.md"       # the fmpy master lives there (issue 21)


def _build_fmu_main():
    sys.path.insert(0, str(ROOT))
    try:
        import build_fmu
    finally:
        sys.path.remove(str(ROOT))
    return build_fmu.main


def test_build_root_is_used_by_run_fmu_dir(capsys):
    from sbcontrol.cli import main
    root = tmpdir() / "myfmus"
    assert _build_fmu_main()([REAL, "--out", str(root)]) == 0
    printed = capsys.readouterr().out
    assert f"FMUs for M = 30 are in {root / 'M30'}/" in printed
    assert (root / "M30" / f"{REAL}_plant.fmu").exists()
    for fmu_dir_arg in (root, root / "M30"):           # the root, or the folder itself
        out = tmpdir()
        assert main(["run", REAL, "--fmu", "--fmu-dir", str(fmu_dir_arg), "--t-end", "0.01",
                     "--out", str(out), "--no-plot"]) == 0
        captured = capsys.readouterr()
        assert "building" not in captured.err           # fresh: nothing rebuilt
        info = json.loads((out / "summary.json").read_text())
        assert info["settings"]["fmus"]["plant"] == str(root / "M30" / f"{REAL}_plant.fmu")
        # named for what it measures: set the inputs + get u through FMI, not the law alone
        assert info["controller_fmu_set_get_time_per_step_s"] > 0
        assert "controller_time_per_evaluation_s" not in info
        assert "controller FMU set inputs + get u" in captured.out
    # the FMUs in ROOT/M30 are built for M = 30
    out = tmpdir() / "not-created"
    assert main(["run", REAL, "--fmu", "--fmu-dir", str(root / "M30"), "--M", "20",
                 "--t-end", "0.01", "--out", str(out)]) == 2
    assert "built for M = 30, not M = 20" in capsys.readouterr().err
    assert not out.exists()


def test_run_fmu_says_when_it_builds(capsys):
    """A --fmu-dir that does not exist is an error (a typo'd folder used to be created and
    built into, issue 21); with --build it is created and built, which is said."""
    from sbcontrol.cli import main
    root = tmpdir() / "empty"
    out = tmpdir() / "o"
    assert main(["run", REAL, "--fmu", "--fmu-dir", str(root), "--M", "12", "--t-end", "0.01",
                 "--out", str(out), "--no-plot"]) == 2
    assert f"--fmu-dir {root}: no such folder; pass --build" in capsys.readouterr().err
    assert not root.exists() and not out.exists()
    assert main(["run", REAL, "--fmu", "--fmu-dir", str(root), "--build", "--M", "12",
                 "--t-end", "0.01", "--out", str(out), "--no-plot"]) == 0
    err = capsys.readouterr().err
    assert f"building the {REAL} FMUs for M = 12 into {root / 'M12'}" in err
    assert (root / "M12" / "build_info.json").exists()


def test_build_fmu_rejects_huge_M(capsys):
    with pytest.raises(SystemExit) as exc:
        _build_fmu_main()([REAL, "--M", "100000"])
    assert exc.value.code == 2
    assert "--M [100000]: must be between 2 and" in capsys.readouterr().err


def test_readme_fmpy_master_runs(capsys):
    """The README's minimal fmpy master gives the in-process numbers."""
    from sbcontrol_core.examples import get_example
    from sbcontrol_core.loop import run_closed_loop
    blocks = [b for b in re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
              if "FMU2Slave" in b]
    assert len(blocks) == 1
    built(REAL, 30)
    code = blocks[0].replace("fmus/build/M30", str(fmu_dir(REAL, 30)))
    code = code.replace("dt, K = 1e-3, 5000", "dt, K = 1e-3, 500")      # 0.5 s suffices here
    exec(compile(code, "README.md", "exec"), {})    # noqa: S102 - our own docs
    line = capsys.readouterr().out.strip().splitlines()[-1]
    ref = run_closed_loop(get_example(REAL), t_end=0.5, dt=1e-3)
    w = np.linalg.norm(ref.w[-1])
    assert line == f"t = 0.5 s: |w| = {w:.2e}, x_inf = {ref.x_inf[-1]:.2e}"


@pytest.mark.parametrize("case", ["proc", "file", "fmi3", "M"])
def test_build_fmu_checks_everything_before_building(case, tmp_path, capsys, monkeypatch):
    """Bad arguments and missing packages are one argparse error before anything is built
    (issue 21: 26 lines of chained tracebacks, or ModuleNotFoundError after the FMI 2 FMUs
    were built)."""
    from fmus import build
    calls = []
    monkeypatch.setattr(build, "build_example", lambda *a, **k: calls.append(a) or {})
    out = tmp_path / "root"
    argv, expected = {
        "proc": ([REAL, "--out", "/proc/sbcontrol-x"], "--out /proc/sbcontrol-x: cannot write"),
        "file": ([REAL, "--out", str(tmp_path / "a-file")], "exists and is not a folder"),
        "fmi3": ([REAL, "--fmi3", "--out", str(out)], "missing packages ['pythonfmu3']"),
        "M": ([REAL, "--M", "30", "1", "--out", str(out)], "--M [1]: must be between 2"),
    }[case]
    (tmp_path / "a-file").write_text("")
    if case == "fmi3":
        import importlib.util
        real = importlib.util.find_spec
        monkeypatch.setattr(importlib.util, "find_spec",
                            lambda name, *a: None if name == "pythonfmu3" else real(name, *a))
    with pytest.raises(SystemExit) as exc:
        _build_fmu_main()(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("build_fmu.py: error: ") and expected in err[-1]
    assert "Traceback" not in "\n".join(err) and calls == [] and not out.exists()


def test_build_fmu_default_M_is_the_one_run_fmu_uses(capsys, monkeypatch):
    """The main job (build_fmu.py, then sbcontrol run --fmu) builds each example at its own
    default M, which --fmu uses: nothing is rebuilt at another M (issue 21: M = 30 built,
    M = 400 used and rebuilt for the hyperbolic examples)."""
    from fmus import build
    from sbcontrol_core.examples import example_names, get_example
    calls = []
    monkeypatch.setattr(build, "build_example", lambda name, M, out: calls.append((name, M))
                        or {})
    assert _build_fmu_main()(["--out", str(tmpdir())]) == 0
    assert sorted(calls) == sorted((n, get_example(n).M) for n in example_names())
    assert ("automatica2023", 400) in calls and ("csl2024", 30) in calls
