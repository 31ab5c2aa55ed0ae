"""`sbcontrol --help`, `list`, `show` and input errors answer without the numerics (issue 21):
no scipy.signal, scipy.stats, numba or matplotlib in sys.modules (their CPU time is printed
by benchmarks/bench_cli.py), and argparse errors are one clean usage plus the near miss."""
import json
import subprocess
import sys

import pytest

HEAVY = ("scipy.signal", "scipy.stats", "numba", "matplotlib")

# runs the command line in a fresh interpreter and reports which heavy modules it loaded
PROBE = """
import json, sys
args, report = json.loads(sys.argv[1]), sys.argv[2]
sys.argv = ["sbcontrol"] + args
rc = None
try:
    from sbcontrol.cli import main
    rc = main()
except SystemExit as exc:
    rc = exc.code
finally:
    heavy = [m for m in {heavy!r} if m in sys.modules]
    with open(report, "w") as fh:
        json.dump({{"rc": rc, "heavy": heavy}}, fh)
""".format(heavy=HEAVY)


def _probe(tmp_path, args):
    report = tmp_path / "report.json"
    proc = subprocess.run([sys.executable, "-c", PROBE, json.dumps(args), str(report)],
                          capture_output=True, text=True, timeout=120)
    return json.loads(report.read_text()), proc


@pytest.mark.parametrize("args,rc", [
    (["--help"], 0),
    (["list"], 0),
    (["show", "csl2024"], 0),
    (["show", "automatica2023-regulation"], 0),
    (["run", "--help"], 0),
    (["run", "csl2042", "--out", "OUT"], 2),                      # argparse: unknown example
    (["run", "csl2024", "--out", "OUT", "--set", "r=1e6"], 2),    # out of its range
    (["run", "csl2024", "--out", "OUT", "--set", "rr=1"], 2),     # unknown parameter
    (["run", "automatica2023", "--out", "OUT", "--set", "w0=5,0,0"], 2),
    (["run", "csl2024", "--out", "OUT", "--M", "1"], 2),
    (["run", "csl2024", "--out", "OUT", "--dt", "0.3"], 2),       # t_end no multiple of dt
    (["run", "csl2024", "--out", "OUT", "--format", "png,jpg"], 2),
    (["rnu"], 2),
])
def test_no_numerics_before_a_run(tmp_path, args, rc):
    args = [str(tmp_path / "out") if a == "OUT" else a for a in args]
    report, proc = _probe(tmp_path, args)
    assert report["rc"] == rc, proc.stderr
    assert report["heavy"] == [], (args, report["heavy"])
    if rc == 2:
        assert not (tmp_path / "out").exists()


def test_example_metadata_without_numerics(tmp_path):
    """Every example registers (parameters, ranges, defaults, diagnostics) without the
    numerics; they are imported by the builders when a loop is built."""
    code = ("import sys; from sbcontrol_core.examples import example_names, get_example\n"
            "for n in example_names():\n"
            "    ex = get_example(n); ex.parameters; ex.diagnostic_names\n"
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip() == "[]"


def _stderr(args):
    return subprocess.run([sys.executable, "-m", "sbcontrol.cli"] + args, capture_output=True,
                          text=True, timeout=120)


def test_argparse_error_is_one_usage_and_the_near_miss(tmp_path):
    proc = _stderr(["run", "csl2042", "--out", str(tmp_path / "o")])
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("usage:") == 1 and proc.stderr.startswith("usage: sbcontrol run ")
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("sbcontrol run: error: argument EXAMPLE: unknown example 'csl2042'; "
                           "did you mean 'csl2024'?")
    proc = _stderr(["lst"])
    assert proc.returncode == 2 and proc.stderr.count("usage:") == 1
    assert "did you mean 'list'?" in proc.stderr.strip().splitlines()[-1]


def test_out_of_range_parameter_names_the_range(tmp_path):
    proc = _stderr(["run", "csl2024", "--set", "r=1e6", "--out", str(tmp_path / "o")])
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "sbcontrol: error: --set r: parameter r=1000000.0 is out of range [-50.0, 50.0] "
        "(r: reaction coefficient of x_t = x_zz + r x, unit 1/s)"]


def test_every_parameter_has_a_finite_range():
    import math
    from sbcontrol_core.examples import example_names, get_example
    for name in example_names():
        for p in get_example(name).parameters:
            assert math.isfinite(p.lower) and math.isfinite(p.upper), (name, p.name)
            p.validate(p.default)                         # the default inside its range
