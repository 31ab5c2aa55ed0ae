"""CLI output files and the README's Python examples."""
import json
import re
from pathlib import Path

import numpy as np
import pytest

from sbcontrol.cli import main
from sbcontrol.results import read_csv

ROOT = Path(__file__).resolve().parents[1]


class _Docs:
    """README.md and docs/*.md as one text: the README links to docs/ for the examples'
    details and the results format (issue 21), whose snippets and claims are checked here."""

    @staticmethod
    def read_text():
        files = [ROOT / "README.md"] + [ROOT / "docs" / f"{name}.md" for name in
                                        ("results", "examples", "fmus", "native")]
        return "\n".join(f.read_text() for f in files)


README = _Docs()


@pytest.mark.parametrize("name,n_w", [("csl2024", 2), ("thesis-neumann", 2)])
def test_cli_writes_result_files(tmp_path, name, n_w):
    out = tmp_path / name
    assert main(["run", name, "--t-end", "0.2", "--dt", "0.002", "--out", str(out)]) == 0
    cols = read_csv(out / "result.csv")
    expected = ["time", "u"] + [f"w[{i + 1}]" for i in range(n_w)] + ["x_inf", "varpi"]
    assert list(cols) == expected
    assert cols["time"].size == 101 and cols["time"][-1] == pytest.approx(0.2)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["final_w_norm"] == pytest.approx(np.hypot(cols["w[1]"][-1], cols["w[2]"][-1]))
    assert summary["max_abs_u"] == pytest.approx(np.max(np.abs(cols["u"])))
    assert summary["controller_time_per_evaluation_s"] > 0
    assert (out / "closed_loop.png").stat().st_size > 10_000


def test_cli_reports_bad_input_clearly(tmp_path, capsys):
    assert main(["run", "csl2024", "--t-end", "0.1", "--dt", "0.03", "--out", str(tmp_path)]) == 2
    assert "integer multiple" in capsys.readouterr().err
    assert main(["run", "csl2024", "--set", "n_fit=0", "--t-end", "0.1", "--out",
                 str(tmp_path)]) == 2
    assert "n_fit" in capsys.readouterr().err


def test_readme_python_examples_run(tmp_path, monkeypatch, capsys):
    """Every ```python block except the fmpy master (tests/test_cli_fmu.py, needs FMUs)."""
    blocks = [b for b in re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
              if "FMU2Slave" not in b]
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        scope = {}
        exec(compile(code, "README.md", "exec"), scope)   # noqa: S102 - our own docs
    assert (tmp_path / "out" / "csl2024" / "result.csv").exists()
    # "your own system" prints its outcome: |w| decays like e^{-t} (pole -1) from 1 at t = 0
    printed = capsys.readouterr().out.splitlines()
    lines = [ln for ln in printed if "|w| =" in ln]
    w = [float(re.search(r"\|w\| = ([-+.e0-9]+)", ln).group(1)) for ln in lines]
    assert len(w) == 6 and w[0] == 1.0
    assert np.log(w[3] / w[5]) / 4.0 == pytest.approx(1.0, rel=0.05)   # t = 6 .. 10 s
    said = re.search(r"prints \|w\| = ([-+.e0-9, ]+) at t = 0, 2", README.read_text())
    assert [float(v) for v in said.group(1).split(",")] == w          # the README says so
    # the hyperbolic snippet prints what the README says it prints
    hyp = [ln for ln in printed if ln.startswith("hyperbolic:")]
    assert len(hyp) == 1 and f"prints `{hyp[0]}`" in README.read_text(), hyp


def test_readme_describes_the_csl2024_varpi_figure():
    """The README's account of |varpi(t)| in the csl2024 figure, measured (issue 10, item 13)."""
    from sbcontrol_core.examples import get_example
    from sbcontrol_core.loop import run_closed_loop
    res = run_closed_loop(get_example("csl2024"))                 # t_end = 5 s, dt = 1 ms
    t, v = res.time, np.abs(res.diagnostics["varpi"])
    late = t > 1.5
    k = int(np.argmax(np.where(late, v, 0.0)))
    window = (t > 1.2) & (t < 1.6)
    t_zero = t[window][np.argmin(v[window])]
    rate = -np.polyfit(t[t >= 2.0], np.log(v[t >= 2.0]), 1)[0]
    text = " ".join(README.read_text().split())

    def e(x):                                                    # 3.3e-04 -> 3.3e-4
        return f"{x:.1e}".replace("e-0", "e-")
    assert (f"ϖ crosses zero at t = {t_zero:.2f} s, peaks at {e(v[k])} at t = {t[k]:.2f} s "
            f"and then decays with the closed-loop ODE (rate {rate:.2f} ≈ its slowest "
            f"eigenvalue −2) to {e(v[-1])} at t = 5 s") in text


@pytest.mark.parametrize("name,columns", [
    ("thesis-rd", ["time", "u", "x_inf", "y", "y_ref", "e_y"]),
    ("rd-dirichlet", ["time", "u", "x_inf", "e_exact", "y"]),
])
def test_cli_no_ode_examples_write_their_columns(tmp_path, name, columns):
    """n_w = 0: no w columns; the tracking error (or the error against the exact
    solution) instead of varpi."""
    out = tmp_path / name
    assert main(["run", name, "--t-end", "0.2", "--dt", "0.002", "--out", str(out)]) == 0
    cols = read_csv(out / "result.csv")
    assert list(cols) == columns
    summary = json.loads((out / "summary.json").read_text())
    assert summary["final_w_norm"] == 0.0
    assert (out / "closed_loop.png").stat().st_size > 10_000
    if name == "thesis-rd":
        np.testing.assert_allclose(cols["e_y"], cols["y"] - cols["y_ref"], atol=1e-15)
