"""Result files of a closed-loop run: result.csv, summary.json, closed_loop.png."""
from __future__ import annotations

import json
import os

import numpy as np

from sbcontrol_core.loop import GROWTH_FLOOR, PEAK_LIMIT

__all__ = ["write_results", "write_csv", "summary", "assess", "plot_closed_loop", "read_csv",
           "log_limits", "log_floor", "diagnostic_info", "column_info", "GROWTH_LIMIT", "PEAK_LIMIT", "GROWTH_FLOOR", "FIGURE_STEMS",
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


def diagnostic_info(result, example=None):
    """{column: Diagnostic} of the result's diagnostic columns, as its example declares
    them (``Example.diagnostic_info``).  A result of an unregistered example (a user's
    ClosedLoopResult) gets signals for ``y``/``y_ref``/``y[i]``/``r[i]``/``w_ref[i]`` and
    errors for the rest."""
    example = example if example is not None else _example(result)
    return column_info(example, result.diagnostics)


def column_info(example, names):
    """{name: Diagnostic} of the diagnostic columns ``names`` as ``example`` (or None)
    declares them, inferred (see :func:`diagnostic_info`) where it does not."""
    from sbcontrol_core.examples import Diagnostic
    declared = {d.name: d for d in (example.diagnostic_info if example is not None else ())}
    return {name: declared.get(name) or _inferred(name, Diagnostic) for name in names}


def headline_error(example, names):
    """(label, columns) of the run's own error among the diagnostic columns ``names``:
    the example's :attr:`~sbcontrol_core.examples.Example.error_columns`; for an example
    that declares none (or a result of no registered example), the first column inferred
    as an error with its siblings (``inv[1..n]`` -> ``inv``); ("x_inf", ()) when there is
    none.  The error of a sample is the largest |column|."""
    names = tuple(names)
    cols = tuple(n for n in (example.error_columns if example is not None else ()) if n in names)
    if not cols:
        info = column_info(example, names)
        errors = [n for n in names if info[n].kind == "error"]
        stem = errors[0].partition("[")[0] if errors else None
        cols = tuple(n for n in errors if n.partition("[")[0] == stem)
    return (cols[0].partition("[")[0] if len(cols) > 1 else cols[0], cols) if cols \
        else ("x_inf", ())


def _inferred(name, Diagnostic):
    base, _, idx = name.partition("[")
    idx = idx.rstrip("]")
    sub = f"_{{{idx}}}" if idx else ""
    if name == "y_ref":
        return Diagnostic(name, "y_r", kind="signal", reference_of="y")
    if base == "w_ref":
        return Diagnostic(name, f"w_{{r,{idx}}}", kind="signal", reference_of=f"w[{idx}]")
    if base == "r":
        return Diagnostic(name, f"r{sub}", kind="signal", reference_of=f"y[{idx}]")
    if base == "y":
        return Diagnostic(name, f"y{sub}", kind="signal")
    label = base.replace("_", r"\_") + sub
    return Diagnostic(name, rf"\mathrm{{{label}}}" if len(base) > 1 else label)


def _references(result, info, prefix):
    """{column: its reference column} for the columns starting with ``prefix``."""
    return {d.reference_of: n for n, d in info.items()
            if d.kind == "signal" and d.reference_of.startswith(prefix)}


def w_reference(result):
    """(K+1, n_w) planned ODE reference w_r(t_k) the loop tracks, or None (w_r = 0).

    From the diagnostic columns the example declares as references of ``w[i]`` (e.g.
    ``w_ref[i]``) when it records them, else
    from the example's ``w_reference(params)``.
    """
    n_w = result.w.shape[1]
    refs = _references(result, diagnostic_info(result), "w[")
    names = [refs.get(f"w[{i + 1}]") for i in range(n_w)]
    if n_w and all(names):
        return np.column_stack([result.diagnostics[n] for n in names])
    ex = _example(result)
    make = ex.w_reference if ex is not None else None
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
    bad = [name for name, col in cols.items()          # all-NaN: not recorded (estimates
           if not np.all(np.isfinite(col)) and not np.all(np.isnan(col))]   # of a state feedback)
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
    label, cols = headline_error(_example(result), result.diagnostics)
    if cols:                             # the example's own error (a tracking error, ...)
        out["error_diagnostic"] = label
        out["final_error"] = float(max(abs(result.diagnostics[n][-1]) for n in cols))
    if mode == "fmu":
        # fmi2SetReal of the controller inputs + fmi2GetReal of u (which evaluates the law)
        out["controller_fmu_set_get_time_per_step_s"] = float(result.controller_time)
    else:
        out["controller_time_per_evaluation_s"] = float(result.controller_time)
    for name, col in result.diagnostics.items():
        out[f"final_abs_{name}"] = float(abs(col[-1]))
    out["changed_parameters"] = changed_parameters(result)
    out["settings"] = result.settings
    return _jsonable(out)


def _jsonable(obj):
    """``obj`` as strict JSON values: numpy scalars as Python ones, NaN and +-inf as None
    (``null``: a value that does not exist, e.g. a timing of zero evaluations)."""
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


FLOOR_EPS = 2.2e-16        # machine precision: the floor line of a log panel


def log_limits(columns, eps=FLOOR_EPS):
    """Log-axis limits (lo, hi) containing every positive finite value of ``columns``.

    Zeros carry no information on a log axis and are left out; values below the machine
    precision floor eps * max (rounding noise) are drawn on the floor line (see
    :func:`log_floor`), so lo is the decade at or below max(smallest value, floor) and hi
    the decade above 1.2 times the largest.
    """
    pos = _positive(columns)
    if pos.size == 0:
        return 1e-3, 1.0
    hi = 10.0 ** np.ceil(np.log10(1.2 * pos.max()))      # headroom above the largest
    lo = 10.0 ** np.floor(np.log10(max(pos.min(), eps * pos.max())))
    return float(min(lo, hi / 10.0)), float(hi)


def log_floor(columns, eps=FLOOR_EPS):
    """The machine-precision floor eps * max of ``columns`` if some value reaches it (within
    a decade), else None."""
    pos = _positive(columns)
    if pos.size == 0:
        return None
    floor = eps * pos.max()
    return float(floor) if pos.min() < 10.0 * floor else None


def _positive(columns):
    vals = np.concatenate([np.abs(np.asarray(c, dtype=float)).ravel() for c in columns])
    return vals[np.isfinite(vals) & (vals > 0)]


def _unit_text(unit):
    """The unit line of an axis label: '(unit)', '(dimensionless)' for '1' or ''."""
    return f"\n({unit})" if unit and unit != "1" else "\n(dimensionless)"


def _unit(example, group):
    return _unit_text((getattr(example, "units", None) or {}).get(group, "1"))


def _state_labels(example, result, n_x):
    """Symbols of the PDE components: the system's ``x_labels`` (the System protocol),
    x_1, x_2, ... when the example gives no system."""
    if example is not None and example.make_system is not None:
        labels = list(example.make_system(result.settings.get("params", {})).x_labels)
        if len(labels) == n_x:
            return labels
    return ["x"] if n_x == 1 else [f"x_{i + 1}" for i in range(n_x)]


def changed_parameters(result, example=None):
    """["name=value", ...] of the parameters that differ from the example's defaults, then
    ["plant.name=value", ...] of the plant's values that differ from the controller's."""
    example = example or _example(result)
    params = result.settings.get("params")
    if example is None or not params:
        return []
    from sbcontrol_core.examples import resolve_parameters
    defaults = resolve_parameters(example)
    plant = result.settings.get("plant_params") or {}
    text = lambda v: ",".join(f"{x:g}" for x in np.atleast_1d(v))  # noqa: E731
    return ([f"{k}={text(v)}" for k, v in params.items() if k in defaults and v != defaults[k]]
            + [f"plant.{k}={text(v)}" for k, v in plant.items()
               if k in params and v != params[k]])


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
_LEGEND = {"loc": "lower right", "bbox_to_anchor": (1.0, 1.0), "fontsize": 7, "frameon": False,
           "borderaxespad": 0.1, "handlelength": 1.8, "columnspacing": 1.0}
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")
_DARK = {"tab:blue": "#0b3c68", "tab:orange": "#8a4200", "tab:green": "#145214",
         "tab:purple": "#4b2d6b", "tab:brown": "#4d2b25", "tab:pink": "#7d2f66",
         "tab:red": "#6e1010"}
_MAX_PANELS = 4               # signal panels per page; heat maps go to a second page then
_HEAT_PIXELS = (1200, 240)    # (time, z) resolution of a heat map image (300 dpi: ~ device)
# "none": PDF and SVG embed the image as it is (no resampling to the output dpi, a
# viewer scales it); the PNG resamples it once, nearest neighbour
_HEAT_INTERPOLATION = "none"
_TITLE_WIDTH = 95             # characters per title line


def _legend(ax):
    """A legend only where it tells something (two or more entries)."""
    if len(ax.get_legend_handles_labels()[0]) > 1:
        ax.legend(**_LEGEND, ncol=min(len(ax.get_legend_handles_labels()[0]), 5))


def _symlog_if_decades(ax, columns, info_key, info):
    """Symmetric-log y axis when a signal's largest value exceeds 1000 times its 90th
    percentile (a spike, e.g. a diverging u, that would flatten the rest); linear
    otherwise (also for a decay to zero).  Records the choice in ``info``."""
    vals = np.abs(np.concatenate([np.asarray(c, dtype=float).ravel() for c in columns]))
    vals = vals[np.isfinite(vals)]
    typical = float(np.percentile(vals, 90)) if vals.size else 0.0   # a spike is above it
    if typical > 0 and vals.max() > 1e3 * typical:
        ax.set_yscale("symlog", linthresh=typical, linscale=0.5)
        info[info_key] = "symlog"
    else:
        info[info_key] = "linear"


def _resample_heat(t, z, data, nt, nz):
    """(nz, nt) image of ``data`` (len(z), len(t)) on fine uniform grids: linear
    interpolation in z between the samples, per-pixel means in t (no banding by the
    M + 1 sample rows, and a bounded image whatever the run's length)."""
    zf = np.linspace(z[0], z[-1], nz)
    j = np.clip(np.searchsorted(z, zf, side="right") - 1, 0, len(z) - 2)
    a = ((zf - z[j]) / (z[j + 1] - z[j]))[:, None]
    if len(t) > nt:                          # means over the samples of each pixel column
        edges = np.linspace(0, len(t), nt + 1).astype(int)
        counts = np.diff(edges)[None, :]
        csum = np.concatenate([np.zeros((data.shape[0], 1)), np.cumsum(
            np.nan_to_num(data, nan=0.0, posinf=0.0, neginf=0.0), axis=1)], axis=1)
        data = (csum[:, edges[1:]] - csum[:, edges[:-1]]) / counts
    return (1 - a) * data[j] + a * data[j + 1]


def _heat_map(fig, ax, result, i, sym, example, info):
    t = result.time
    M = result.x.shape[2] - 1
    z = np.arange(M + 1) / M
    data = result.x[:, i, :].T
    finite = data[np.isfinite(data)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
    vfull = max(abs(lo), abs(hi), 1e-12)
    vmax = float(np.percentile(np.abs(finite), 99.5)) if finite.size else 0.0
    vmax = vfull if vmax > 0.5 * vfull else max(vmax, 1e-12)    # clip outliers only
    extend = {(False, False): "neither", (True, False): "min", (False, True): "max",
              (True, True): "both"}[(lo < -vmax, hi > vmax)]
    image = _resample_heat(t, z, data, *_HEAT_PIXELS)
    dt_half = 0.5 * (t[1] - t[0]) if t.size > 1 else 0.5
    mesh = ax.imshow(image, origin="lower", aspect="auto", cmap="RdBu_r", vmin=-vmax,
                     vmax=vmax, interpolation=_HEAT_INTERPOLATION,
                     extent=(t[0] - dt_half * (t.size == 1), t[-1] + dt_half * (t.size == 1),
                             0.0, 1.0))
    fig.colorbar(mesh, ax=ax, extend=extend, pad=0.01,
                 label=f"${sym}(z,t)$ " + _unit(example, 'x').strip())
    ax.set_ylabel("position $z$\n(dimensionless)")
    note = f"${sym}$ in [{lo:.3g}, {hi:.3g}]"
    if extend != "neither":
        note += f"; colours clipped at $\\pm${vmax:.3g} (arrows)"
    ax.set_title(note, fontsize=7, loc="right")
    info[sym] = {"vmax": vmax, "min": lo, "max": hi, "extend": extend,
                 "image_shape": image.shape}


def _pair(ax, t, y, ref, color, label, ref_label):
    """Output solid, its reference dashed in a darker shade of the same colour on top."""
    ax.plot(t, y, "-", color=color, lw=1.6, label=f"${label}$", zorder=2)
    if ref is not None:
        ax.plot(t, ref, "--", color=_DARK.get(color, "black"), lw=1.0, zorder=3,
                label=f"${ref_label}$ (reference)")


def _log_panel(ax, t, cols, info, key):
    """|columns| on a log axis whose limits contain the data, with the machine-precision
    floor drawn where some value reaches it."""
    floor = log_floor([c for _, c, _ in cols])
    for name, col, label in cols:
        a = np.abs(col)
        if floor is not None:
            a = np.where(a < floor, floor, a)            # rounding noise: on the floor line
        ax.semilogy(t, np.where(a > 0, a, np.nan), label=_magnitude(label), lw=1.2)
    lim = log_limits([c for _, c, _ in cols])
    ax.set_ylim(*lim)
    if floor is not None:
        ax.axhline(floor, color="0.5", lw=0.8, ls=":", zorder=1)
        ax.text(0.005, floor, " machine precision", color="0.4", fontsize=6,
                va="bottom", ha="left", transform=ax.get_yaxis_transform())
    info[key] = lim
    info[key.replace("ylim", "floor")] = floor


def _magnitude(label):
    """$|label|$, or $label$ when it is a magnitude or norm already (|..|, \\|..\\|)."""
    return f"${label}$" if "|" in label else f"$|{label}|$"


def _panels(result, example, dinfo):
    """The signal panels in order: [(kind, payload)]."""
    panels = [("u", None), ("w", None)]
    outputs = [n for n, d in dinfo.items() if d.kind == "signal" and not d.reference_of]
    refs = {d.reference_of: n for n, d in dinfo.items() if d.kind == "signal" and d.reference_of}
    if result.w.shape[1] == 0:
        panels.remove(("w", None))
    if outputs:
        panels.append(("y", (outputs, refs)))
    errors = [n for n, d in dinfo.items() if d.kind in ("error", "estimate")]
    if errors:
        panels.append(("errors", errors))
    return panels


def plot_closed_loop(result, path, status=None, formats=("png",)):
    """The figure of a run: u(t), w(t) with its reference, the outputs with theirs, the
    error diagnostics on a log axis, and a heat map of every PDE component x(z, t).

    One page ``<path>`` when everything fits in four panels (one PDE component); otherwise
    the signal panels (at most four) are ``<path>`` and the heat maps a second page
    ``<stem>_2.<fmt>``.  Written in every format of ``formats`` (PNG at
    300 dpi; PDF and SVG vector, heat maps embedded as images).  A heat map's colour range
    is clipped at the 99.5th percentile of |x| when the largest |x| exceeds it more than
    twice (the t = 0 input jump would wash out the rest); clipped values are marked by the
    colour bar's arrows and the panel states the full range; u has its own never-clipped
    panel.  ``status``: a line stating why the run is not ok (in red).  Returns {panel:
    info} (limits, scales, labels, the files written) for checks.
    """
    import textwrap

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    example = _example(result)
    dinfo = diagnostic_info(result, example)
    n_x = result.x.shape[1]
    t = result.time
    panels = _panels(result, example, dinfo)
    heat_apart = len(panels) + n_x > _MAX_PANELS
    info = {"files": []}
    title = _title(result, example)
    if status:
        title += "\n" + status
    title = "\n".join(textwrap.fill(line, _TITLE_WIDTH) for line in title.split("\n"))
    info["title"] = title
    stem = os.path.splitext(str(path))[0]
    pages = [("signals", panels + ([] if heat_apart else [("x", i) for i in range(n_x)]))]
    if heat_apart:
        pages.append(("heat maps", [("x", i) for i in range(n_x)]))
    syms = _state_labels(example, result, n_x)
    with plt.rc_context(_STYLE):
        for page, (what, items) in enumerate(pages):
            _page(plt, result, example, dinfo, syms, info, title, status, stem, formats,
                  page, what, items)
    return info


# one style for every figure: paper-sized text (7.0 in wide = a two-column page width)
_STYLE = {"font.size": 8, "axes.labelsize": 8, "axes.titlesize": 8, "xtick.labelsize": 7,
          "ytick.labelsize": 7, "legend.fontsize": 7, "mathtext.fontset": "cm",
          "pdf.fonttype": 42}          # SVG: glyphs as paths (no font needed to view)


def _page(plt, result, example, dinfo, syms, info, title, status, stem, formats, page,
      what, items):
    t = result.time
    """One page of the figure: ``items`` [(kind, payload)] from top to bottom."""
    heights = [2.0 if kind == "x" else 1.5 for kind, _ in items]
    fig, axes = plt.subplots(len(items), 1, figsize=(7.0, sum(heights) + 0.9),
                             sharex=True, constrained_layout=True, squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    axes = axes[:, 0]
    for ax, (kind, payload) in zip(axes, items):
        if kind == "x":
            _heat_map(fig, ax, result, payload, syms[payload], example, info)
        elif kind == "u":
            _u_panel(ax, result, example, info)
        elif kind == "w":
            _w_panel(ax, result, example, info)
        elif kind == "y":
            _y_panel(ax, result, dinfo, *payload, info)
        else:
            _error_panel(ax, result, dinfo, payload, info)
        ax.grid(True, which="major", lw=0.3, alpha=0.5)
    axes[-1].set_xlabel("time $t$ (s)")
    info.setdefault("pages", []).append([kind for kind, _ in items])
    info.setdefault("labels", []).extend(
        [a.get_ylabel() for a in fig.axes if a.get_ylabel()] + [axes[-1].get_xlabel()])
    axes[-1].set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
    page_title = title if page == 0 else f"{title.splitlines()[0]}: {what}"
    fig.suptitle(page_title, fontsize=9, color="tab:red" if status and page == 0
                 else "black")
    page_stem = stem if page == 0 else f"{stem}_{page + 1}"
    import logging
    quiet = logging.getLogger("fontTools")       # font subsetting notes for PDF (type 42)
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        for fmt in formats:
            kw = {"pil_kwargs": {"compress_level": 3}} if fmt == "png" else {}
            fig.savefig(f"{page_stem}.{fmt}", dpi=300, **kw)
            info["files"].append(f"{page_stem}.{fmt}")
            fig.set_layout_engine("none")       # laid out once: the other formats reuse it
    finally:
        quiet.setLevel(level)
        plt.close(fig)


def _inset_if_short(ax, t, columns, key, info):
    """An inset with the first part of the window when the signals settle early (their
    deviation from the final value stays below 1 % of its largest after 20 % of the
    window, e.g. rd-dirichlet's e^{-pi^2 t}): the dynamics otherwise fill a sliver."""
    dev = np.concatenate([np.abs(np.asarray(c, dtype=float).reshape(len(t), -1)
                                 - np.asarray(c, dtype=float).reshape(len(t), -1)[-1])
                          for c in columns], axis=1).max(axis=1)
    if t.size < 20 or not np.all(np.isfinite(dev)) or dev.max() <= 0:
        return
    k = int(np.nonzero(dev > 0.01 * dev.max())[0][-1])
    span = t[-1] - t[0]
    if t[k] - t[0] > 0.2 * span:
        return
    t_end = t[0] + max(1.5 * (t[k] - t[0]), 0.02 * span)
    ins = ax.inset_axes([0.5, 0.35, 0.47, 0.55])
    for line in ax.get_lines():
        ins.plot(line.get_xdata(), line.get_ydata(), color=line.get_color(),
                 ls=line.get_linestyle(), lw=line.get_linewidth() * 0.8)
    ins.set_xlim(t[0], t_end)
    window = t <= t_end
    vals = np.concatenate([np.asarray(c, dtype=float).reshape(len(t), -1)[window].ravel()
                           for c in columns])
    pad = 0.05 * (vals.max() - vals.min() or 1.0)
    ins.set_ylim(vals.min() - pad, vals.max() + pad)
    ins.tick_params(labelsize=6)
    ins.set_xlabel("$t$ (s)", fontsize=6, labelpad=1)
    ins.grid(True, lw=0.3, alpha=0.5)
    info[key] = (float(t[0]), float(t_end))


def _u_panel(ax, result, example, info):
    cols = result.columns()
    names = [n for n in cols if n == "u" or n.startswith("u[")]
    for k, name in enumerate(names):
        label = "u" if name == "u" else f"u_{{{name[2:-1]}}}"
        ax.plot(result.time, cols[name], lw=1.4, label=f"${label}$",
                color="tab:red" if name == "u" else _COLORS[k % len(_COLORS)])
    _symlog_if_decades(ax, [cols[n] for n in names], "u_scale", info)
    if info["u_scale"] == "linear":
        _inset_if_short(ax, result.time, [cols[n] for n in names], "u_inset", info)
    ax.set_ylabel(f"input $u(t)${_unit(example, 'u')}")
    info["u_ylim"] = tuple(float(v) for v in ax.get_ylim())
    _legend(ax)


def _w_panel(ax, result, example, info):
    t = result.time
    ref = w_reference(result)
    for i in range(result.w.shape[1]):
        _pair(ax, t, result.w[:, i], None if ref is None else ref[:, i],
              _COLORS[i % len(_COLORS)], f"w_{{{i + 1}}}", f"w_{{r,{i + 1}}}")
    _symlog_if_decades(ax, [result.w] + ([] if ref is None else [ref]), "w_scale", info)
    if info["w_scale"] == "linear":
        _inset_if_short(ax, t, [result.w], "w_inset", info)
    ax.set_ylabel(f"ODE state $w(t)${_unit(example, 'w')}")
    info["reference"] = ref is not None
    if ref is not None:
        err = np.linalg.norm(result.w - ref, axis=1)
        ax.text(0.99, 0.04, f"$|w(T) - w_r(T)|$ = {err[-1]:.2e}", fontsize=7, ha="right",
                va="bottom", transform=ax.transAxes,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})
    _legend(ax)


def _y_panel(ax, result, dinfo, outputs, refs, info):
    t = result.time
    for k, name in enumerate(outputs):
        ref = refs.get(name)
        _pair(ax, t, result.diagnostics[name],
              None if ref is None else result.diagnostics[ref], _COLORS[k % len(_COLORS)],
              dinfo[name].label, None if ref is None else dinfo[ref].label)
    units = {dinfo[n].unit for n in outputs}
    unit = _unit_text(units.pop() if len(units) == 1 else "1")
    symbols = ", ".join(f"${dinfo[n].label}$" for n in outputs)
    ax.set_ylabel(("output " if len(outputs) == 1 else "outputs ") + symbols
                  + (",\nreference" if any(n in refs for n in outputs) else "") + unit)
    _inset_if_short(ax, t, [result.diagnostics[n] for n in outputs], "y_inset", info)
    info["outputs"] = {n: refs.get(n) for n in outputs}
    if "reference" not in info:
        info["reference"] = False
    _legend(ax)


def _error_panel(ax, result, dinfo, names, info):
    t = result.time
    cols = [(n, result.diagnostics[n], dinfo[n].label) for n in names
            if not np.all(np.isnan(result.diagnostics[n]))]      # e.g. estimates not recorded
    if cols:
        _log_panel(ax, t, cols, info, "diagnostics_ylim")
    units = {dinfo[n].unit for n in names}
    unit = _unit_text(units.pop() if len(units) == 1 else "1")
    kinds = {dinfo[n].kind for n in names}
    what = "errors" if kinds == {"error"} else "estimation errors" if kinds == {"estimate"} \
        else "errors and estimation errors"
    common = {dinfo[n].description.split(" (")[0] for n in names}
    if len(cols) == 1:
        ylabel = _magnitude(cols[0][2]) + unit
    elif len(common) == 1 and "" not in common:       # e.g. the invariants inv[i]
        ylabel = f"|{common.pop()}|" + unit
    else:
        ylabel = what + unit
    ax.set_ylabel(ylabel)
    info["diagnostics_ylabel"] = ylabel
    info["diagnostics"] = [n for n, _, _ in cols]
    _legend(ax)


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
        json.dump(info, fh, indent=2, allow_nan=False)     # strict JSON: null, never NaN
    from . import rope_figures          # rope-transport's Figs. 4.1-4.4 (docs/ropes.md)
    if plot:
        note = None if info["status"] == "ok" else \
            f"{info['status'].upper()}: {info['status_message']}"
        plot_closed_loop(rope_figures.overview(result), os.path.join(out_dir, "closed_loop.png"),
                         status=note, formats=formats)
    rope_figures.write_figures(result, out_dir, plot)
    return info
