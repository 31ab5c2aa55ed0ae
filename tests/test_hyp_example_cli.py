"""`sbcontrol run automatica2023` outputs and the example's plumbing."""
import json
import os

import numpy as np

from sbcontrol.cli import main
from sbcontrol_core.examples import get_example
from sbcontrol_core.examples import automatica2023 as ex
from sbcontrol.results import read_csv


def test_cli_run_writes_outputs(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "automatica2023", "--t-end", "0.1", "--out", str(out)]) == 0
    cols = read_csv(out / "result.csv")
    assert list(cols) == ["time", "u[1]", "u[2]", "w[1]", "w[2]", "w[3]", "x_inf", "inv[1]", "inv[2]"]
    assert cols["time"].size == 51 and np.all(np.isfinite(np.column_stack(list(cols.values()))))
    info = json.loads((out / "summary.json").read_text())
    assert info["settings"]["M"] == get_example("automatica2023").M
    assert os.path.getsize(out / "closed_loop.png") > 10_000
    # inv = x_-(0) - kappa(w) at t = 0: x_-(0, 0) = 0 and kappa(w(0)) = (-1, 0)
    assert abs(cols["inv[1]"][0] - 1.0) < 1e-12 and abs(cols["inv[2]"][0]) < 1e-12


def test_cli_rejects_bad_parameter(tmp_path, capsys):
    assert main(["run", "automatica2023", "--t-end", "0.1", "--set", "dtau=-1",
                 "--out", str(tmp_path)]) == 2
    assert "dtau" in capsys.readouterr().err


def test_shipped_kernel_file(tmp_path, monkeypatch):
    monkeypatch.setenv("SBCONTROL_KERNEL_DIR", str(tmp_path))
    path = ex.write_kernel_file(N=25)
    assert path == ex.kernel_file(25) and os.path.getsize(path) < 200_000
    monkeypatch.setenv("SBCONTROL_CACHE", str(tmp_path / "empty-cache"))
    ker = ex.make_kernel(25)          # read from the shipped file, no solve, no cache write
    assert ker.N == 25 and not os.path.exists(tmp_path / "empty-cache")
