"""Ctrl-C ends a run (issue 21): SIGINT sent to a running loop in a subprocess, in-process
and through the FMUs: exit status 130, one line on stderr, the rows computed so far in
result.csv, summary.json "interrupted"; the older results in DIR stay until the run ends;
a second run on the same DIR is refused while the first one runs."""
import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_support import REAL, built, fmu_dir
from sbcontrol.cli import OUTPUTS, main
from sbcontrol.results import read_csv

# the command line with a progress bar that says when the loop runs (sample 200)
PROBE = str(Path(__file__).resolve().parent / "interrupt_probe.py")


def _interrupted_run(out, extra=()):
    argv = ["run", REAL, "--t-end", "200", "--out", str(out), *extra]
    proc = subprocess.Popen([sys.executable, PROBE, *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line == "RUNNING\n", proc.stderr.read()
        # while it runs: the older results are untouched, a second run is refused
        assert (out / "result.csv").read_text() == "an older run"
        assert main(["run", REAL, "--t-end", "0.01", "--out", str(out), "--no-plot"]) == 2
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, stderr


@pytest.mark.parametrize("fmu", [False, True], ids=["in-process", "fmu"])
def test_sigint_ends_the_run_and_keeps_the_rows(tmp_path, capsys, fmu):
    extra = ()
    if fmu:
        built(REAL, 30)
        extra = ("--fmu", "--fmu-dir", str(fmu_dir(REAL, 30)))
    out = tmp_path / "o"
    out.mkdir()
    for name in OUTPUTS:
        (out / name).write_text("an older run")
    rc, stderr = _interrupted_run(out, extra)
    assert "another sbcontrol run is writing there (pid" in capsys.readouterr().err
    assert rc == 130, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sbcontrol: interrupted at t = "), stderr
    cols = read_csv(out / "result.csv")
    n = cols["time"].size
    assert n >= 200 and f"the {n} samples computed are in {out}" in lines[0]
    assert np.allclose(cols["time"], np.arange(n) * 1e-3, rtol=0, atol=1e-12)
    assert np.all(np.isfinite(cols["u"])) and abs(cols["u"][0] + 6.0217699) < 1e-6
    info = json.loads((out / "summary.json").read_text())
    assert info["status"] == "interrupted" and info["samples"] == n
    assert "Traceback" not in info["status_message"]
    # the older run's figures are gone (they belong to no row written); no temporary folder
    assert sorted(p.name for p in out.iterdir()) == [".sbcontrol.lock", "result.csv",
                                                     "summary.json"]
    # the folder is free again
    assert main(["run", REAL, "--t-end", "0.01", "--out", str(out), "--no-plot"]) == 0
