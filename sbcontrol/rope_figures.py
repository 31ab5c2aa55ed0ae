"""Figures of the ``rope-transport`` example like thesis Figs. 4.1-4.4, and an animation.

:func:`write_figures` (called by :func:`sbcontrol.results.write_results`) writes, for a
rope-transport run only,

* ``fig4_1_reference.png`` -- reference snapshots of the rod (top view) and the paths of its
  end points (dash-dotted);
* ``fig4_2_ropes_3d.png`` -- 3D snapshots of rod and ropes, the ropes fading with time, the
  reference rod dashed;
* ``fig4_3_ropes_top.png`` -- their projection onto the horizontal plane;
* ``fig4_4_pose.png`` -- x_m, y_m, theta against their references, transition start/end
  marked, closed and open loop (the other loop run in-process with the same settings), and
  the pose error on a log axis;
* ``rope_transport.gif`` -- the 3D scene animated (matplotlib's PillowWriter; skipped with
  a note in the returned dict when pillow is missing).

:func:`overview` gives the generic ``closed_loop.png`` only the pose error as its error
panel (the other diagnostic columns are signals: pose, tricopter positions, deflections).
"""
from __future__ import annotations

import os
from dataclasses import replace

import numpy as np

__all__ = ["EXAMPLE", "FILES", "overview", "write_figures", "rope_geometry"]

EXAMPLE = "rope-transport"
FILES = ("fig4_1_reference.png", "fig4_2_ropes_3d.png", "fig4_3_ropes_top.png",
         "fig4_4_pose.png", "rope_transport.gif")
SNAPSHOTS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0)


def overview(result):
    """``result`` with only the e_pose diagnostic (rope-transport), else ``result``."""
    if result.example != EXAMPLE or "e_pose" not in result.diagnostics:
        return result
    return replace(result, diagnostics={"e_pose": result.diagnostics["e_pose"]})


def _model(result):
    from sbcontrol_core.examples import get_example, resolve_parameters
    from sbcontrol_core.examples.rope_transport import model_of
    ex = get_example(EXAMPLE)
    return ex, model_of(resolve_parameters(ex, result.settings.get("params", {})))


def rope_geometry(model, w, x):
    """Rod end points (2, 2) and rope polylines (2, M+1, 3) (x, y, height) of one sample."""
    M = x.shape[1] - 1
    z = np.arange(M + 1) / M
    p = model.attachment_points(w)
    off = model.rope_offsets(x, z)
    ropes = np.empty((2, M + 1, 3))
    for i in range(2):
        ropes[i, :, 0] = p[i, 0] + off[2 * i]
        ropes[i, :, 1] = p[i, 1] + off[2 * i + 1]
        ropes[i, :, 2] = z * model.P.L
    return p, ropes


def _ref_ends(model, t):
    pos = model.pose_reference(float(t))[0]
    return model.attachment_points(pos)


def _indices(result, times):
    return [int(np.argmin(np.abs(result.time - t))) for t in times if t <= result.time[-1] + 1e-9]


def _fig41(model, path, t_end):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 5.5), constrained_layout=True)
    ts = np.linspace(0.0, t_end, 1201)
    ends = np.array([_ref_ends(model, t) for t in ts])
    for i, col in enumerate(("tab:blue", "tab:orange")):
        ax.plot(ends[:, i, 0], ends[:, i, 1], "-.", color=col, lw=1.2, label=f"path of end {i + 1}")
    # snapshots equally spaced in progress phi (not in time: the start and end are slow)
    from scipy.optimize import brentq
    from sbcontrol_core.hyperbolic.ropes import smoothstep9
    T = model.t1 - model.t0
    for a, phi in enumerate(np.linspace(0.0, 1.0, 9)):
        tau = phi if phi in (0.0, 1.0) else brentq(lambda s: smoothstep9(s)[0] - phi, 0.0, 1.0)
        t = model.t0 + T * tau
        e = _ref_ends(model, t)
        ax.plot(e[:, 0], e[:, 1], "-", color="k", lw=2, alpha=0.35 + 0.65 * phi)
        c = e.mean(axis=0)
        ax.plot(*c, "k.", ms=4)
        ax.annotate(f"{t:.2f} s", c, textcoords="offset points", xytext=(5, 4), fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"Fig. 4.1: reference rod snapshots, t = {model.t0:g}..{model.t1:g} s, equally "
                 "spaced in progress\n(centre (0,0) -> (1,2), clockwise quarter turn)", fontsize=8)
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_scene(ax, model, result, ks, three_d, alpha_min=0.15):
    n = len(ks)
    for a, k in enumerate(ks):
        alpha = 1.0 - (1.0 - alpha_min) * a / max(n - 1, 1)
        t = result.time[k]
        p, ropes = rope_geometry(model, result.w[k], result.x[k])
        ref = _ref_ends(model, t)
        col = "tab:blue"
        if three_d:
            for i in range(2):
                ax.plot(ropes[i, :, 0], ropes[i, :, 1], ropes[i, :, 2], color="tab:brown", alpha=alpha, lw=1)
                ax.plot([ropes[i, -1, 0]], [ropes[i, -1, 1]], [ropes[i, -1, 2]], "^", color="0.3",
                        alpha=alpha, ms=4)
            ax.plot(p[:, 0], p[:, 1], [0, 0], "-", color=col, lw=2.5, alpha=max(alpha, 0.4))
            ax.plot(ref[:, 0], ref[:, 1], [0, 0], "--", color="k", lw=1, alpha=max(alpha, 0.4))
        else:
            for i in range(2):
                ax.plot(ropes[i, :, 0], ropes[i, :, 1], color="tab:brown", alpha=alpha, lw=1)
                ax.plot(ropes[i, -1, 0], ropes[i, -1, 1], "^", color="0.3", alpha=alpha, ms=4)
            ax.plot(p[:, 0], p[:, 1], "-", color=col, lw=2.5, alpha=max(alpha, 0.4))
            ax.plot(ref[:, 0], ref[:, 1], "--", color="k", lw=1, alpha=max(alpha, 0.4))


def _scene_limits(model, result):
    pts = []
    for k in range(0, result.time.size, max(1, result.time.size // 200)):
        p, ropes = rope_geometry(model, result.w[k], result.x[k])
        pts.append(ropes[:, :, :2].reshape(-1, 2))
        pts.append(p)
    pts = np.vstack(pts)
    lo, hi = pts.min(axis=0) - 0.2, pts.max(axis=0) + 0.2
    return lo, hi


def _mode(result):
    loop = int(result.settings.get("params", {}).get("loop", 0))
    return "open loop" if loop else "closed loop"


def _fig42(model, result, path):
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(7, 6), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    _draw_scene(ax, model, result, _indices(result, SNAPSHOTS), True)
    lo, hi = _scene_limits(model, result)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0, model.P.L)
    ax.set_box_aspect((hi[0] - lo[0], hi[1] - lo[1], model.P.L))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("height above the rod (m)")
    ax.view_init(elev=22, azim=-60)
    ax.set_title(f"Fig. 4.2: {_mode(result)}, snapshots t = {', '.join(f'{t:g}' for t in SNAPSHOTS if t <= result.time[-1])} s\n"
                 "ropes fade with time; rod solid, reference rod dashed; tricopters ^",
                 fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig43(model, result, path):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 5.5), constrained_layout=True)
    _draw_scene(ax, model, result, _indices(result, SNAPSHOTS), False)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.set_title(f"Fig. 4.3: {_mode(result)}, Fig. 4.2 projected onto the horizontal plane\n"
                 "rod solid (blue), reference dashed, ropes brown, tricopters ^", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _other_loop(result):
    """The same run with the other ``loop`` value, in-process (for Fig. 4.4)."""
    from sbcontrol_core.examples import get_example
    from sbcontrol_core.loop import ClosedLoopAborted, run_closed_loop
    s = result.settings
    params = dict(s.get("params", {}))
    params["loop"] = 1 - int(params.get("loop", 0))
    try:
        return run_closed_loop(get_example(EXAMPLE), t_end=s.get("t_end"), dt=s.get("dt"),
                               M=s.get("M", 50), params=params)
    except ClosedLoopAborted as exc:
        return exc.result


def _fig44(model, result, other, path):
    import matplotlib.pyplot as plt
    runs = [result, other] if other is not None else [result]
    fig, axes = plt.subplots(4, 1, figsize=(7, 8), sharex=True, constrained_layout=True)
    names = (("x_m", "x_m_ref", "$x_m$ (m)"), ("y_m", "y_m_ref", "$y_m$ (m)"),
             ("theta", "theta_ref", r"$\theta$ (rad)"))
    for ax, (n, nr, lab) in zip(axes, names):
        ax.plot(result.time, result.diagnostics[nr], "k--", lw=1.2, label="reference")
        for r, col in zip(runs, ("tab:blue", "tab:red")):
            ax.plot(r.time, r.diagnostics[n], color=col, label=_mode(r))
        ax.set_ylabel(lab)
    ax = axes[3]
    for r, col in zip(runs, ("tab:blue", "tab:red")):
        e = np.abs(r.diagnostics["e_pose"])
        ax.semilogy(r.time, np.where(e > 0, e, np.nan), color=col,
                    label=f"{_mode(r)}: e_pose(T) = {e[-1]:.1e}")
    ax.axhline(1e-3, color="0.5", lw=0.8, ls=":")
    ax.set_ylabel("pose error |e|")
    for ax in axes:
        for t in (model.t0, model.t1):
            ax.axvline(t, color="0.5", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(result.time[0], result.time[-1])
    axes[0].set_title(f"Fig. 4.4: pose against the reference (transition {model.t0:g}..{model.t1:g} s "
                      "dotted); closed and open loop", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _animation(model, result, path, fps=10, frame_dt=0.2):
    try:
        import PIL  # noqa: F401  (PillowWriter needs pillow)
    except ImportError:
        return "pillow not installed: no animation"
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    ks = _indices(result, np.arange(0.0, result.time[-1] + 1e-9, frame_dt))
    lo, hi = _scene_limits(model, result)
    fig = plt.figure(figsize=(5.5, 5), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")

    def draw(a):
        ax.cla()
        k = ks[a]
        _draw_scene(ax, model, result, [k], True)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(0, model.P.L)
        ax.set_box_aspect((hi[0] - lo[0], hi[1] - lo[1], model.P.L))
        ax.view_init(elev=22, azim=-60)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"rope-transport, {_mode(result)}: t = {result.time[k]:5.2f} s", fontsize=9)
    anim = FuncAnimation(fig, draw, frames=len(ks))
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return ""


def write_figures(result, out_dir, plot=True):
    """Figures 4.1-4.4 and the animation of a rope-transport run into ``out_dir``.

    Older ones there are removed first (also with ``plot`` False).  Returns
    {file: note} of what was written (empty for other examples).
    """
    if result.example != EXAMPLE:
        return {}
    for name in FILES:
        path = os.path.join(out_dir, name)
        if os.path.exists(path):
            os.remove(path)
    if not plot or result.time.size < 2:
        return {}
    import matplotlib
    matplotlib.use("Agg")
    ex, model = _model(result)
    out = {}
    _fig41(model, os.path.join(out_dir, FILES[0]), max(result.time[-1], model.t1 + 1.0))
    _fig42(model, result, os.path.join(out_dir, FILES[1]))
    _fig43(model, result, os.path.join(out_dir, FILES[2]))
    other = _other_loop(result)
    _fig44(model, result, other, os.path.join(out_dir, FILES[3]))
    for name in FILES[:4]:
        out[name] = ""
    note = _animation(model, result, os.path.join(out_dir, FILES[4]))
    out[FILES[4]] = note
    return out
