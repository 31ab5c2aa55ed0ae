"""`sbcontrol run` rejects careless input with one line and exit status 2, before simulating
(issue 10, items 1-3, 6, 7)."""
import os
import stat

import pytest

import sbcontrol.cli as cli
from sbcontrol.cli import M_MAX, main

SHORT = ["--t-end", "0.01", "--dt", "0.001"]


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if a closed loop (in-process or FMU) or an FMU build is started."""
    def forbidden(*args, **kwargs):
        raise AssertionError("simulated although the input is invalid")
    import sbcontrol.cosim
    import sbcontrol_core.loop
    monkeypatch.setattr(sbcontrol_core.loop, "run_closed_loop", forbidden)
    monkeypatch.setattr(sbcontrol.cosim, "run_fmu_closed_loop", forbidden)
    monkeypatch.setattr(sbcontrol.cosim, "ensure_fmus", forbidden)


def _one_line_error(capsys):
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("sbcontrol: error: ")
    assert "Traceback" not in captured.err and captured.out == ""
    return lines[0]


@pytest.mark.parametrize("item,expected", [
    ("k0=abc", "--set k0: 'abc' is not a number"),
    ("k0=", "--set k0: '' is not a number"),
    ("w0=1,abc", "--set w0: '1,abc' is not 2 comma-separated numbers"),
    ("w0=1", "parameter w0 must have 2 entries"),
    ("=3", "--set expects NAME=VALUE"),
    ("k0", "--set expects NAME=VALUE"),
    ("nosuch=1", "has no parameter 'nosuch'; known: ['r', 'k0'"),
    ("n_fit=3.5", "parameter n_fit must be an integer"),
    ("n_fit=1e9", "out of range [1, 30]"),
    ("k0=nan", "parameter k0 must be finite"),
])
@pytest.mark.parametrize("fmu", [False, True])
def test_bad_set_values(tmp_path, capsys, no_simulation, item, expected, fmu):
    out = tmp_path / "o"
    argv = ["run", "csl2024", "--set", item, "--out", str(out)] + (["--fmu"] if fmu else [])
    assert main(argv) == 2
    assert expected in _one_line_error(capsys)
    assert not out.exists()                    # nothing created for a rejected run


def test_out_is_an_existing_file(tmp_path, capsys, no_simulation):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    assert main(["run", "automatica2023", "--out", str(afile)]) == 2
    assert f"--out {afile}: exists and is not a folder" in _one_line_error(capsys)
    assert afile.read_text() == "keep me"


def test_out_is_empty(capsys, no_simulation):
    assert main(["run", "csl2024", "--out", ""]) == 2
    assert "--out needs a folder name" in _one_line_error(capsys)


def test_out_below_a_file(tmp_path, capsys, no_simulation):
    (tmp_path / "afile").write_text("")
    assert main(["run", "csl2024", "--out", str(tmp_path / "afile" / "sub")]) == 2
    assert "cannot write there" in _one_line_error(capsys)


def _read_only_folder(tmp_path):
    """A folder this process cannot create files in (root ignores mode bits: use /sys)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        open(folder / "probe", "w").close()
    except PermissionError:
        return folder
    os.remove(folder / "probe")
    folder.chmod(stat.S_IRWXU)
    if os.path.isdir("/sys"):
        try:
            open("/sys/sbcontrol_probe", "w").close()
        except OSError:
            return "/sys"
    pytest.skip("no read-only folder available")


def test_out_in_a_read_only_folder(tmp_path, capsys, no_simulation):
    folder = _read_only_folder(tmp_path)
    for out in (str(folder), os.path.join(str(folder), "new")):
        assert main(["run", "csl2024", "--out", out]) == 2
        msg = _one_line_error(capsys)
        assert f"--out {out}: cannot write there" in msg


@pytest.mark.parametrize("M,expected", [
    (100000, f"--M 100000: must be between 2 and {M_MAX}"),
    (1, f"--M 1: must be between 2 and {M_MAX}"),
    (-5, f"--M -5: must be between 2 and {M_MAX}"),
])
def test_sensor_resolution_is_bounded(tmp_path, capsys, no_simulation, M, expected):
    assert main(["run", "csl2024", "--M", str(M), "--out", str(tmp_path / "o")]) == 2
    assert expected in _one_line_error(capsys)


def test_recorded_size_is_bounded(tmp_path, capsys, no_simulation):
    """(K+1) samples x n_x (M+1) PDE values are recorded: 1e5 s at 1 ms would need GiBs."""
    assert main(["run", "automatica2023", "--t-end", "1e5", "--dt", "1e-3",
                 "--out", str(tmp_path / "o")]) == 2
    msg = _one_line_error(capsys)
    # 1e8 + 1 samples x 4 components x 401 samples each
    assert "100000001 samples x 1604 PDE values" in msg and "GiB" in msg


def test_every_example_has_fewer_pde_components_than_the_size_bound():
    """The size check skips building the system when (K+1) N_X_BOUND (M+1) values fit:
    a bound only if no registered example has more PDE components (rope-transport: 8)."""
    from sbcontrol.cli import N_X_BOUND
    from sbcontrol_core.examples import example_names, get_example, resolve_parameters
    for name in example_names():
        ex = get_example(name)
        if ex.make_system is not None:
            assert ex.make_system(resolve_parameters(ex)).n_x <= N_X_BOUND, name


@pytest.mark.parametrize("opt,value", [("--dt", "-1e-3"), ("--dt", "-0.001"),
                                       ("--t-end", "-1e-3"), ("--t-end", "-2"),
                                       ("--dt", "0"), ("--dt", "nan"), ("--dt", "inf")])
def test_negative_or_non_finite_times(tmp_path, capsys, no_simulation, opt, value):
    assert main(["run", "csl2024", opt, value, "--out", str(tmp_path / "o")]) == 2
    name = opt.lstrip("-").replace("-", "_")
    assert f"{name} must be finite and positive, got" in _one_line_error(capsys)


def test_fmu_dir_needs_fmu(tmp_path, capsys, no_simulation):
    assert main(["run", "csl2024", "--fmu-dir", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "--fmu-dir needs --fmu" in _one_line_error(capsys)


def test_show_lists_every_parameter(capsys):
    from sbcontrol_core.examples import get_example
    assert main(["show", "csl2024"]) == 0
    out = capsys.readouterr().out
    assert "--t-end 5 s, --dt 0.001 s, --M 30" in out
    rows = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ")}
    for p in get_example("csl2024").parameters:
        key = p.name + (f"[{p.size}]" if p.size else "")
        assert key in rows, key
    assert rows["n_fit"].split()[1:5] == ["12", "[1,", "30]", "integer"]
    assert "controller FMU" in rows["n_fit"] and "plant FMU" in rows["N_plant"]
    assert "both FMUs" in rows["r"] and "1/s" in rows["r"]
    assert rows["w0[2]"].split()[1] == "2,-2"
    assert main(["show", "automatica2023"]) == 0
    rows = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()
            if line.startswith("  ")}
    assert "0 or 1" in rows["cascaded"] and "[1e-05, 0.1]" in rows["plant_h"]
    assert rows["plant_h"].split()[1:5] == ["0.002", "[1e-05,", "0.1]", "s"]


def test_help_is_clean(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    top = capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    run = capsys.readouterr().out
    for text in (top, run):
        assert "`" not in text
        usage = text.split("\n\n")[0]
        for opt in ("--out DIR", "--set NAME=VALUE", "--fmu", "--fmu-dir", "--no-plot",
                    "--t-end", "--dt", "--M"):
            assert opt in usage, (opt, usage)
    flat = " ".join(run.split())
    # every registered example appears in the grouped defaults (new examples add groups)
    assert "final time in s (default: 3 for automatica2023;" in flat and "5 for csl2024" in flat
    assert "sample period in s; T must be a multiple (default: 0.002 for automatica2023" in flat
    assert "the M+1 points z = 0, 1/M, ..., 1" in flat
    assert "Exit status: 0 success; 2 bad input" in flat


def test_progress_bar_is_off_in_a_log(monkeypatch):
    """stdout and stderr in one log file: no bar that could share the summary's line."""
    import io
    log = io.StringIO()
    monkeypatch.setattr(cli.sys, "stderr", log)
    bar = cli.progress_bar(100, "csl2024")
    bar.update(100)
    bar.close()
    assert bar.disable and log.getvalue() == ""
