"""sbcontrol run rope-transport: result columns, the figures and the animation."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.mark.slow   # ~30 s: the four figures and the GIF; test_ropes_control / _fmu run by default
def test_cli_rope_transport_writes_columns_figures_and_animation(tmp_path, capsys):
    from sbcontrol.cli import main
    from sbcontrol.results import read_csv
    from sbcontrol.rope_figures import FILES
    out = tmp_path / "rope"
    assert main(["run", "rope-transport", "--t-end", "1", "--out", str(out)]) == 0
    cols = read_csv(out / "result.csv")
    for name in ("time", "x_m", "y_m", "theta", "x_m_ref", "y_m_ref", "theta_ref", "e_pose",
                 "u[1]", "u[4]", "r1x", "r2y", "dq1x@0.5", "dq2y@1"):
        assert name in cols, name
    np.testing.assert_allclose(cols["x_m"], cols["w[1]"], rtol=0, atol=0)
    # initial pose error of Fig. 4.4 and the half-sine rope (zero offset at the tricopter)
    assert abs(cols["e_pose"][0] - np.hypot(0.25, np.pi / 6)) < 1e-12
    assert abs(cols["dq1x@0.5"][0] - 0.05 / np.sqrt(2)) < 1e-3
    assert abs(cols["dq1x@1"][0]) < 1e-4
    for name in FILES:
        assert (out / name).stat().st_size > 1000, name
    from PIL import Image
    with Image.open(out / "rope_transport.gif") as im:
        assert im.n_frames == 6                          # t = 0, 0.2, .., 1.0
    # a --no-plot rerun leaves no stale figure
    assert main(["run", "rope-transport", "--t-end", "0.1", "--no-plot", "--out", str(out)]) == 0
    assert not any((out / name).exists() for name in FILES)
    assert not (out / "closed_loop.png").exists()
