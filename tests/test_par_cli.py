"""CLI output files and the README's Python examples."""
import json
import re
from pathlib import Path

import numpy as np
import pytest

from sbcontrol.cli import main
from sbcontrol.results import read_csv

README = Path(__file__).resolve().parents[1] / "README.md"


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


def test_readme_python_examples_run(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        scope = {}
        exec(compile(code, "README.md", "exec"), scope)   # noqa: S102 - our own docs
    assert (tmp_path / "out" / "csl2024" / "result.csv").exists()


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
