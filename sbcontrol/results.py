"""Result files of a closed-loop run: result.csv, summary.json, closed_loop.png."""
from __future__ import annotations

import json
import os

import numpy as np

__all__ = ["write_results", "write_csv", "summary", "plot_closed_loop", "read_csv"]


def write_csv(result, path):
    """``result.csv``: header row, one row per sample instant (full precision)."""
    cols = result.columns()
    data = np.column_stack(list(cols.values()))
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")


def read_csv(path):
    """Read a ``result.csv`` back as name -> column array."""
    with open(path) as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(names)}


def summary(result):
    """Final norms, max |u|, wall time and controller time per evaluation."""
    out = {
        "example": result.example,
        "t_end": float(result.time[-1]),
        "samples": int(result.time.size),
        "final_w_norm": float(np.linalg.norm(result.w[-1])),
        "final_x_inf": float(result.x_inf[-1]),
        "max_abs_u": float(np.max(np.abs(result.u))),
        "wall_time_s": float(result.wall_time),
        "controller_time_per_evaluation_s": float(result.controller_time),
    }
    for name, col in result.diagnostics.items():
        out[f"final_abs_{name}"] = float(abs(col[-1]))
    out["settings"] = _jsonable(result.settings)
    return out


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def plot_closed_loop(result, path):
    """Paper-style figure: heat map of x(z, t) with u, w(t) and the diagnostics."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_x = result.x.shape[1]
    M = result.x.shape[2] - 1
    z = np.arange(M + 1) / M
    # output-regulation examples: controlled output y against the reference r (linear
    # panel, paper Fig. 10); the remaining diagnostics (errors) on the log panel
    track = [n for n in result.diagnostics if n.startswith(("y[", "r["))]
    errors = {n: c for n, c in result.diagnostics.items() if n not in track}
    n_rows = n_x + 3 + (1 if track else 0)
    fig, axes = plt.subplots(n_rows, 1, figsize=(7.5, 2.2 * n_rows), sharex=True,
                             constrained_layout=True)
    t = result.time
    for i in range(n_x):
        ax = axes[i]
        data = result.x[:, i, :].T
        vmax = max(float(np.percentile(np.abs(data), 99.5)), 1e-12)   # the t=0 input jump
        mesh = ax.pcolormesh(t, z, data, shading="auto", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        fig.colorbar(mesh, ax=ax, label="x" if n_x == 1 else f"x{i + 1}")
        ax.set_ylabel("z")
    cols = result.columns()
    ax = axes[n_x]
    for name in cols:
        if name.startswith("u"):
            ax.plot(t, cols[name], color="tab:red" if name == "u" else None, label=name)
    ax.set_ylabel("input")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[n_x + 1]
    for i in range(result.w.shape[1]):
        ax.plot(t, result.w[:, i], label=f"w{i + 1}")
    ax.set_ylabel("ODE state")
    ax.legend(loc="upper right", fontsize=8)
    if track:
        ax = axes[n_x + 2]
        for name in track:
            ax.plot(t, result.diagnostics[name], "--" if name.startswith("r") else "-", label=name)
        ax.set_ylabel("output, reference")
        ax.legend(loc="upper right", fontsize=8)
    ax = axes[-1]
    for name, col in errors.items():
        ax.semilogy(t, np.maximum(np.abs(col), 1e-16), label=f"|{name}|")
    ax.set_ylabel("diagnostics")
    ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"{result.example}: closed loop ({result.settings.get('mode', '')})")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_results(result, out_dir, plot=True):
    """Write result.csv, summary.json and (optionally) closed_loop.png to ``out_dir``."""
    os.makedirs(out_dir, exist_ok=True)
    write_csv(result, os.path.join(out_dir, "result.csv"))
    info = summary(result)
    with open(os.path.join(out_dir, "summary.json"), "w") as fh:
        json.dump(info, fh, indent=2)
    if plot:
        plot_closed_loop(result, os.path.join(out_dir, "closed_loop.png"))
    return info
