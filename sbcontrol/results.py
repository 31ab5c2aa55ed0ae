"""Result files of a closed-loop run: result.csv, summary.json, closed_loop.png."""
from __future__ import annotations

import json
import os

import numpy as np

from sbcontrol_core.loop import GROWTH_FLOOR, PEAK_LIMIT

__all__ = ["write_results", "write_csv", "summary", "assess", "plot_closed_loop", "read_csv",
           "log_limits", "GROWTH_LIMIT", "PEAK_LIMIT", "GROWTH_FLOOR", "FIGURE_STEMS",
           "FORMATS"]

# The loop is reported as diverged when its state (max of |w - w_r| and x_inf) at t_end
# exceeds GROWTH_LIMIT times its value at t = 0, or at any instant PEAK_LIMIT times it (an
# unstable loop cut off mid-oscillation: csl2024 with k0 = -6 over 2 s ends at 9.1x but
# peaks at 640x; the stable examples peak at <= 11.4x, parabolic-linear-neumann), both at
# least GROWTH_FLOOR (rounding noise on a zero initial state is no divergence), or when
# any recorded value is not finite.  (PEAK_LIMIT also stops the loop mid-run:
# sbcontrol_core.loop.Recorder.)
GROWTH_LIMIT = 10.0
FIGURE_STEMS = ("closed_loop", "closed_loop_2")     # a second page for > 4 signal panels
FORMATS = ("png", "pdf", "svg")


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


def _example(result):
    from sbcontrol_core.base import SbcontrolError
    from sbcontrol_core.examples import get_example
    try:
        return get_example(result.example)
    except SbcontrolError:
        return None


# diagnostic columns that are signals (drawn on a linear axis), not errors (log axis)
_SIGNALS = ("y", "y_ref")


def _is_signal(name):
    return name in _SIGNALS or name.startswith(("w_ref[", "y[", "r["))


def _tracked(result):
    """Controlled output y[i] and reference r[i] columns of an output-regulation example."""
    return [n for n in result.diagnostics if n.startswith(("y[", "r["))]


def w_reference(result):
    """(K+1, n_w) planned ODE reference w_r(t_k) the loop tracks, or None (w_r = 0).

    From the diagnostic columns ``w_ref[1..n_w]`` when the example records them, else
    from the example's ``w_reference(params)``.
    """
    n_w = result.w.shape[1]
    names = [f"w_ref[{i + 1}]" for i in range(n_w)]
    if n_w and all(n in result.diagnostics for n in names):
        return np.column_stack([result.diagnostics[n] for n in names])
    ex = _example(result)
    make = getattr(ex, "w_reference", None)
    ref = make(result.settings.get("params", {})) if make is not None else None
    if ref is None:
        return None
    return np.array([np.asarray(ref(t), dtype=float) for t in result.time]).reshape(
        result.time.size, -1)


def _state_size(result, ref):
    """max(|w(t) - w_r(t)|, x_inf(t)) per sample: what a diverging loop makes grow."""
    e = result.w if ref is None else result.w - ref
    return np.maximum(np.linalg.norm(e, axis=1), np.abs(result.x_inf))


def assess(result, ref=None):
    """("ok" | "diverged", message) from the recorded rows (see ``GROWTH_LIMIT``)."""
    cols = result.columns()
    bad = [name for name, col in cols.items() if not np.all(np.isfinite(col))]
    if bad:
        k = min(int(np.argmin(np.isfinite(cols[n]))) for n in bad)
        return "diverged", (f"non-finite values in {', '.join(bad)} from t = "
                            f"{result.time[k]:g} s on")
    s = _state_size(result, ref)
    what = "max(|w - w_r|, x_inf)" if ref is not None else "max(|w|, x_inf)"
    if s[-1] > GROWTH_LIMIT * max(s[0], GROWTH_FLOOR):
        return "diverged", (f"{what} grew from {s[0]:.3g} at t = 0 to {s[-1]:.3g} at t = "
                            f"{result.time[-1]:g} s (more than {GROWTH_LIMIT:g}x)")
    k = int(np.argmax(s))
    if s[k] > PEAK_LIMIT * max(s[0], GROWTH_FLOOR):
        return "diverged", (f"{what} grew from {s[0]:.3g} at t = 0 to {s[k]:.3g} at t = "
                            f"{result.time[k]:g} s (more than {PEAK_LIMIT:g}x)")
    return "ok", ""


def summary(result, stopped=None, status=None):
    """Final norms, max |u|, status, wall time and controller timing (see README).

    ``stopped``: message of a loop that ended mid-run, with ``status`` "stopped"
    (default), "diverged" (stopped at its bound) or "interrupted" (Ctrl-C).
    """
    ref = w_reference(result)
    status_ok, message = assess(result, ref)
    if stopped:
        status, message = status or "stopped", stopped
    else:
        status = status_ok
    mode = result.settings.get("mode", "")
    out = {
        "example": result.example,
        "status": status,
        "status_message": message,
        "t_end": float(result.time[-1]),
        "samples": int(result.time.size),
        "final_w_norm": float(np.linalg.norm(result.w[-1])),
        "final_x_inf": float(result.x_inf[-1]),
        "max_abs_u": float(np.max(np.abs(result.u))),
        "wall_time_s": float(result.wall_time),
    }
    if ref is not None:
        err = np.linalg.norm(result.w - ref, axis=1)
        out["final_tracking_error"] = float(err[-1])      # |w(T) - w_r(T)|
    for name in ("e_y", "e_exact"):      # output tracking error / error to the exact solution
        if name in result.diagnostics:
            out[f"final_{name}"] = float(np.abs(result.diagnostics[name][-1]))
    if mode == "fmu":
        # fmi2SetReal of the controller inputs + fmi2GetReal of u (which evaluates the law)
        out["controller_fmu_set_get_time_per_step_s"] = float(result.controller_time)
    else:
        out["controller_time_per_evaluation_s"] = float(result.controller_time)
    for name, col in result.diagnostics.items():
        out[f"final_abs_{name}"] = float(abs(col[-1]))
    out["changed_parameters"] = changed_parameters(result)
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


def log_limits(columns, decades=12):
    """Log-axis limits (lo, hi) from the positive finite values of ``columns``.

    Zeros carry no information on a log axis and are left out (not floored): lo is the
    decade below the 1st percentile of the positive values (dips below it leave the
    axis), hi the decade above 1.2 times the largest, at most ``decades`` decades apart.
    """
    vals = np.concatenate([np.abs(np.asarray(c, dtype=float)).ravel() for c in columns])
    pos = vals[np.isfinite(vals) & (vals > 0)]
    if pos.size == 0:
        return 1e-3, 1.0
    hi = 10.0 ** np.ceil(np.log10(1.2 * pos.max()))      # headroom above the largest
    lo = 10.0 ** np.floor(np.log10(np.percentile(pos, 1.0)))
    lo = min(max(lo, hi * 10.0 ** -decades), hi / 10.0)
    return float(lo), float(hi)


def _unit(example, group):
    unit = (getattr(example, "units", None) or {}).get(group, "")
    return f" ({unit})" if unit and unit != "1" else ""


def _state_labels(example, result, n_x):
    """Symbols of the PDE components: x, or x₋,ᵢ / x₊,ᵢ for a hyperbolic system."""
    if n_x == 1:
        return ["x"]
    system = None
    if example is not None and example.make_system is not None:
        system = example.make_system(result.settings.get("params", {}))
    n_minus = getattr(system, "n_minus", None)
    if n_minus is None:
        return [f"x_{i + 1}" for i in range(n_x)]
    return ([f"x_{{-,{i + 1}}}" for i in range(n_minus)]
            + [f"x_{{+,{i + 1}}}" for i in range(n_x - n_minus)])


def _diag_panel(names):
    """(y label, legend labels) of the log panel of the diagnostic columns."""
    if list(names) == ["varpi"]:
        return (r"$|\varpi(t)|$",
                [r"$|\varpi| = |y - \kappa(w)|$ (disturbance of the target ODE)"])
    if names and all(n.startswith("inv[") for n in names):
        return (r"invariant $|x_-(0) - \kappa|$",
                [rf"$|x_{{-,{n[4:-1]}}}(0,t) - \kappa_{{{n[4:-1]}}}(t,w)|$" for n in names])
    known = {"e_y": r"$|y - y_{ref}|$ (tracking error)",
             "e_w": r"$|w - w_{ref}|$ (tracking error)", "varpi": r"$|\varpi|$"}
    return "|errors|", [known.get(n, f"|{n}|") for n in names]


def changed_parameters(result, example=None):
    """["name=value", ...] of the parameters that differ from the example's defaults."""
    example = example or _example(result)
    params = result.settings.get("params")
    if example is None or not params:
        return []
    from sbcontrol_core.examples import resolve_parameters
    defaults = resolve_parameters(example)
    return [f"{k}={','.join(f'{x:g}' for x in np.atleast_1d(v))}"
            for k, v in params.items() if k in defaults and v != defaults[k]]


def _title(result, example):
    s = result.settings
    parts = [f"{result.example}: closed loop ({s.get('mode', '')})"]
    if "dt" in s:
        parts.append(f"dt = {1e3 * s['dt']:g} ms")
    if "M" in s:
        parts.append(f"M = {s['M']}")
    changed = changed_parameters(result, example)
    if changed:
        parts.append(" ".join(changed))
    return ", ".join(parts)


# legends in one row above their panel (inside they hide data, beside they squeeze all panels)
_LEGEND = {"loc": "lower right", "bbox_to_anchor": (1.0, 1.0), "fontsize": 8, "frameon": False,
           "borderaxespad": 0.1, "handlelength": 1.5, "columnspacing": 1.0}


def plot_closed_loop(result, path, status=None, formats=("png",)):
    """closed_loop.png: heat maps of x(z, t), u(t), w(t) (and w_r), the diagnostics.

    A heat map's colour range is clipped at the 99.5th percentile of |x| when the
    largest |x| exceeds it more than twice (the t = 0 input jump would wash out the
    rest); clipped values are marked by the colour bar's arrows and every panel
    states the full range.  u(t) has its own
    never-clipped panel.  ``status``: a line stating why the run is not ok (in red).
    Returns {panel: info} (limits, clipping) for checks.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    example = _example(result)
    n_x = result.x.shape[1]
    M = result.x.shape[2] - 1
    z = np.arange(M + 1) / M
    track = _tracked(result)                 # y against r (paper Fig. 10), if recorded
    n_rows = n_x + 3 + (1 if track else 0)
    heights = [1.6 if n_x > 1 else 2.2] * n_x + [1.6, 1.6] + ([1.6] if track else []) + [1.8]
    fig, axes = plt.subplots(n_rows, 1, figsize=(7.5, sum(heights) + 0.6), sharex=True,
                             constrained_layout=True, gridspec_kw={"height_ratios": heights})
    t = result.time
    info = {}
    for i, sym in enumerate(_state_labels(example, result, n_x)):
        ax = axes[i]
        data = result.x[:, i, :].T
        finite = data[np.isfinite(data)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
        vfull = max(abs(lo), abs(hi), 1e-12)
        vmax = float(np.percentile(np.abs(finite), 99.5)) if finite.size else 0.0
        vmax = vfull if vmax > 0.5 * vfull else max(vmax, 1e-12)    # clip outliers only
        extend = {(False, False): "neither", (True, False): "min", (False, True): "max",
                  (True, True): "both"}[(lo < -vmax, hi > vmax)]
        mesh = ax.pcolormesh(t, z, data, shading="auto", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        fig.colorbar(mesh, ax=ax, extend=extend, label=f"${sym}(z,t)${_unit(example, 'x')}")
        ax.set_ylabel("z")
        note = f"${sym}$ in [{lo:.3g}, {hi:.3g}]"
        if extend != "neither":
            note += f"; colours clipped at ±{vmax:.3g} (arrows)"
        ax.set_title(note, fontsize=8, loc="right")
        info[sym] = {"vmax": vmax, "min": lo, "max": hi, "extend": extend}
    cols = result.columns()
    ax = axes[n_x]
    u_names = [n for n in cols if n == "u" or n.startswith("u[")]
    for name in u_names:
        label = "u" if name == "u" else f"$u_{name[2:-1]}$"
        ax.plot(t, cols[name], label=label, color="tab:red" if name == "u" else None)
    ax.set_ylabel(f"input u(t){_unit(example, 'u')}")
    info["u_ylim"] = tuple(float(v) for v in ax.get_ylim())
    ax.legend(**_LEGEND, ncol=len(ax.get_lines()))
    ax = axes[n_x + 1]
    ref = w_reference(result)
    for i in range(result.w.shape[1]):
        line, = ax.plot(t, result.w[:, i], label=f"$w_{i + 1}$")
        if ref is not None:
            ax.plot(t, ref[:, i], "--", color=line.get_color(), lw=1)
    if result.w.shape[1]:
        ax.set_ylabel(f"ODE state w(t){_unit(example, 'w')}")
    else:                         # no ODE: the flat output and its reference, if recorded
        for name, style in (("y", "-"), ("y_ref", "--")):
            if name in result.diagnostics:
                ax.plot(t, result.diagnostics[name], style, label=name)
        ax.set_ylabel("flat output y(t)" if ax.lines else "(no ODE)")
    info["reference"] = ref is not None
    if ref is not None:
        ax.plot([], [], "--", color="0.4", lw=1, label="reference $w_r$ (dashed)")
        err = np.linalg.norm(result.w - ref, axis=1)
        ax.text(0.99, 0.05, f"tracking error $|w(T) - w_r(T)|$ = {err[-1]:.2e}", fontsize=8,
                ha="right", va="bottom", transform=ax.transAxes,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})
    if ax.lines:
        ax.legend(**_LEGEND, ncol=len(ax.get_lines()))
    if track:
        ax = axes[n_x + 2]
        for name in track:
            ax.plot(t, result.diagnostics[name], "--" if name.startswith("r") else "-",
                    label=f"${name[0]}_{name[2:-1]}$")
        ax.set_ylabel("output y, reference r")
        ax.legend(**_LEGEND, ncol=len(ax.get_lines()))
    ax = axes[-1]
    errors = {n: c for n, c in result.diagnostics.items() if not _is_signal(n)}
    ylabel, labels = _diag_panel(list(errors))
    for (name, col), label in zip(errors.items(), labels):
        a = np.abs(col)
        ax.semilogy(t, np.where(a > 0, a, np.nan), label=label)     # zeros: no point
    if errors:
        info["diagnostics_ylim"] = log_limits(errors.values())
        ax.set_ylim(*info["diagnostics_ylim"])
    ax.set_ylabel(ylabel)
    if ax.lines:
        ax.legend(**_LEGEND, ncol=len(ax.get_lines()))
    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(t[0], t[-1])
    title = _title(result, example)
    if status:
        import textwrap
        title += "\n" + textwrap.fill(status, 110)
    fig.suptitle(title, fontsize=10, color="tab:red" if status else "black")
    info["title"], info["diagnostics_ylabel"] = title, ylabel
    stem = os.path.splitext(path)[0]
    for fmt in formats:
        fig.savefig(f"{stem}.{fmt}", dpi=300)
    plt.close(fig)
    return info


def write_results(result, out_dir, plot=True, stopped=None, formats=FORMATS, status=None):
    """Write result.csv, summary.json and (``plot``) the figure(s) to ``out_dir``.

    The figure is ``closed_loop.<fmt>`` for every format of ``formats`` (a second page
    ``closed_loop_2.<fmt>`` when the example records more signals than fit on one).  Older
    figures in ``out_dir`` are removed, so that every file there belongs to this run.
    ``stopped``/``status``: see :func:`summary`.  Returns the summary dict.
    """
    os.makedirs(out_dir, exist_ok=True)
    for stem in FIGURE_STEMS:
        for fmt in FORMATS:
            old = os.path.join(out_dir, f"{stem}.{fmt}")
            if os.path.exists(old):
                os.remove(old)
    write_csv(result, os.path.join(out_dir, "result.csv"))
    info = summary(result, stopped, status)
    with open(os.path.join(out_dir, "summary.json"), "w") as fh:
        json.dump(info, fh, indent=2)
    if plot:
        note = None if info["status"] == "ok" else \
            f"{info['status'].upper()}: {info['status_message']}"
        plot_closed_loop(result, os.path.join(out_dir, "closed_loop.png"), status=note,
                         formats=formats)
    return info
