"""Figures fit for a paper (issue 21): PDF/SVG next to the PNG, every axis with its quantity
and unit, log limits containing the data, at most four signal panels per page, heat maps
resampled to a bounded image, symlog for a signal spanning decades."""
import dataclasses

import numpy as np
import pytest

from sbcontrol.cli import main
from sbcontrol.results import FLOOR_EPS, log_limits, plot_closed_loop
from sbcontrol_core.loop import ClosedLoopResult


def _synthetic(example="synthetic", n=401, n_x=1, diagnostics=None, u=None, w=None):
    t = np.linspace(0.0, 4.0, n)
    x = np.sin(np.pi * np.linspace(0, 1, 31))[None, None, :] * np.exp(-t)[:, None, None]
    return ClosedLoopResult(
        example=example, time=t, u=(np.exp(-t) if u is None else u)[:, None],
        w=np.column_stack([np.exp(-t), -np.exp(-2 * t)]) if w is None else w,
        x_inf=np.exp(-t), x=np.repeat(x, n_x, axis=1),
        diagnostics=diagnostics if diagnostics is not None else {"e": np.exp(-9 * t)})


def _has_unit(label):
    return label.rstrip().endswith(")") and "(" in label


def test_formats_written_and_every_axis_labelled(tmp_path):
    res = _synthetic()
    info = plot_closed_loop(res, tmp_path / "f.png", formats=("png", "pdf", "svg"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf", "f.png", "f.svg"]
    assert (tmp_path / "f.pdf").read_bytes().startswith(b"%PDF")
    assert b"<svg" in (tmp_path / "f.svg").read_bytes()[:2000]
    from PIL import Image
    with Image.open(tmp_path / "f.png") as im:
        dpi = im.info.get("dpi", (0, 0))
    assert round(dpi[0]) == 300
    assert info["pages"] == [["u", "w", "errors", "x"]]
    assert len(info["labels"]) >= 6 and all(_has_unit(lab) for lab in info["labels"]), \
        info["labels"]
    assert "time $t$ (s)" in info["labels"]


def test_log_panel_limits_contain_the_data_with_a_floor(tmp_path):
    t = np.linspace(0.0, 4.0, 401)
    e = np.exp(-9 * t)                      # reaches 2e-16 (machine precision) at t = 4
    e[300:] = 1e-18                         # rounding noise below the floor
    res = _synthetic(diagnostics={"e": e, "f": 1e-3 * np.exp(-t)})
    info = plot_closed_loop(res, tmp_path / "f.png")
    lo, hi = info["diagnostics_ylim"]
    floor = info["diagnostics_floor"]
    assert floor == pytest.approx(FLOOR_EPS * 1.0)
    above = np.abs(np.r_[e, 1e-3 * np.exp(-t)])
    above = above[above >= floor]
    assert lo <= above.min() and hi >= above.max()       # nothing of the data cut off
    assert (lo, hi) == log_limits([e, 1e-3 * np.exp(-t)])


def test_spike_gets_a_symlog_axis_containing_it(tmp_path):
    t = np.linspace(0.0, 4.0, 401)
    u = np.sin(t)
    u[-1] = 1e27                            # the diverged run of issue 21
    info = plot_closed_loop(_synthetic(u=u), tmp_path / "f.png")
    assert info["u_scale"] == "symlog"
    lo, hi = info["u_ylim"]
    assert lo <= u.min() and hi >= 1e27
    assert plot_closed_loop(_synthetic(), tmp_path / "g.png")["u_scale"] == "linear"


def test_heat_map_image_is_bounded(tmp_path):
    from sbcontrol.results import _HEAT_PIXELS
    for n in (51, 20001):
        info = plot_closed_loop(_synthetic(n=n), tmp_path / f"f{n}.png")
        assert info["x"]["image_shape"] == (_HEAT_PIXELS[1], min(n, _HEAT_PIXELS[0]))


def test_regulation_figure_has_at_most_four_panels_per_page(tmp_path):
    n = 201
    t = np.linspace(0.0, 2.0, n)
    r = np.column_stack([0.4 * np.cos(5 * t), -0.4 * np.sin(5 * t)])
    y = r + 0.1 * np.exp(-3 * t)[:, None]
    diag = {"y[1]": y[:, 0], "y[2]": y[:, 1], "r[1]": r[:, 0], "r[2]": r[:, 1],
            "e_y": np.max(np.abs(y - r), axis=1), "e_wo": 0.1 * np.exp(-4 * t),
            "e_x": 0.2 * np.exp(-4 * t)}
    res = _synthetic("automatica2023-regulation", n=n, n_x=4, diagnostics=diag,
                     w=np.column_stack([np.exp(-t), np.exp(-2 * t), np.exp(-3 * t)]))
    res = dataclasses.replace(res, u=np.column_stack([np.cos(t), np.sin(t)]))
    info = plot_closed_loop(res, tmp_path / "closed_loop.png", formats=("png",))
    assert info["pages"] == [["u", "w", "y", "errors"], ["x", "x", "x", "x"]]
    assert (tmp_path / "closed_loop_2.png").exists()
    assert info["outputs"] == {"y[1]": "r[1]", "y[2]": "r[2]"}      # paired with its reference
    assert info["diagnostics"] == ["e_y", "e_wo", "e_x"]             # declared, not guessed
    assert all(_has_unit(lab) for lab in info["labels"]), info["labels"]


def test_cli_format_option(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["run", "csl2024", "--t-end", "0.02", "--dt", "0.002", "--out", str(out)]
    assert main(argv) == 0
    assert {p.name for p in out.glob("closed_loop.*")} == {"closed_loop.png", "closed_loop.pdf",
                                                          "closed_loop.svg"}
    assert main(argv + ["--format", "pdf"]) == 0
    assert {p.name for p in out.glob("closed_loop.*")} == {"closed_loop.pdf"}
    with pytest.raises(SystemExit) as exc:
        main(argv + ["--format", "gif"])
    assert exc.value.code == 2
    assert "give a comma-separated subset of png,pdf,svg" in capsys.readouterr().err


def test_early_dynamics_get_an_inset(tmp_path):
    """rd-dirichlet's case: u = e^{-pi^2 t} x ... settles in the first 10 % of the window."""
    t = np.linspace(0.0, 4.0, 1001)                 # the time grid of _synthetic
    fast = plot_closed_loop(_synthetic(n=1001, u=np.exp(-np.pi ** 2 * t)), tmp_path / "f.png")
    assert fast["u_scale"] == "linear"              # a decay to 1e-17 is no spike
    t0, t1 = fast["u_inset"]
    settle = t[np.nonzero(np.exp(-np.pi ** 2 * t) > 0.01)[0][-1]]
    assert t0 == 0.0 and settle < t1 < 0.25 * 4.0
    slow = plot_closed_loop(_synthetic(n=1001, u=np.cos(t)), tmp_path / "g.png")
    assert "u_inset" not in slow
