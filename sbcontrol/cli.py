"""Command line of sbcontrol: close the sampled loop of a paper example and write its results.

    sbcontrol list                      the examples
    sbcontrol show EXAMPLE              its parameters (defaults, bounds, units, which FMU reads them)
    sbcontrol run EXAMPLE --out DIR     result.csv, summary.json, closed_loop.png in DIR

Exit status: 0 success; 2 bad input (nothing simulated); 3 the loop diverged or stopped
mid-run (the rows computed so far are written); 1 an unexpected error.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from fmus.build import M_MAX      # the one limit of M, shared with build_fmu.py
from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import example_names, get_example, resolve_parameters

__all__ = ["main", "progress_bar", "build_parser", "M_MAX", "MAX_RECORDED_VALUES",
           "EXIT_OK", "EXIT_USAGE", "EXIT_DIVERGED"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_DIVERGED = 0, 1, 2, 3

# result arrays hold (samples) x (PDE components) x (M + 1) doubles: 1e8 values = 0.8 GB
MAX_RECORDED_VALUES = 100_000_000

_SYNOPSIS = ("sbcontrol run EXAMPLE --out DIR [--t-end T] [--dt DT] [--M M] "
             "[--set NAME=VALUE ...] [--fmu [--fmu-dir DIR]] [--no-plot]\n"
             "       sbcontrol show EXAMPLE\n"
             "       sbcontrol list")


def progress_bar(total, label):
    """A tqdm bar on stderr for the closed loops' ``progress`` (after 2 s, terminals only).

    When stderr is not a terminal (a log file, often shared with stdout) the bar is off, so
    that it never shares a line with the summary printed at the end.
    """
    from tqdm import tqdm
    return tqdm(total=total, desc=label, unit="sample", delay=2.0, leave=False,
                disable=None, file=sys.stderr)


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


def _join_negative_values(argv):
    """``--dt -1e-3`` -> ``--dt=-1e-3``: argparse reads ``-1e-3`` as an option otherwise
    (it only recognises negative numbers like ``-1`` or ``-0.5``)."""
    out = []
    for arg in argv:
        if out and out[-1] in ("--t-end", "--dt", "--M") and arg.startswith("-") \
                and _is_number(arg):
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def _defaults_text(attr, fmt=str):
    groups = {}
    for name in example_names():
        groups.setdefault(fmt(getattr(get_example(name), attr)), []).append(name)
    return "; ".join(f"{v} for {', '.join(names)}" for v, names in groups.items())


def build_parser():
    """The argparse parser of ``sbcontrol``."""
    doc = __doc__.split("\n\n")
    parser = argparse.ArgumentParser(
        prog="sbcontrol", usage=_SYNOPSIS, description=doc[0], epilog=doc[-1].strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="{run,show,list}")
    run = sub.add_parser(
        "run", help="run the closed loop of an example", usage=_SYNOPSIS.split("\n")[0],
        description="Close the sampled loop (zero-order hold) of EXAMPLE and write "
                    "DIR/result.csv, DIR/summary.json and DIR/closed_loop.png.",
        epilog=doc[-1].strip())
    names = example_names()
    run.add_argument("example", metavar="EXAMPLE", choices=names,
                     help=f"one of {', '.join(names)}")
    run.add_argument("--out", required=True, metavar="DIR",
                     help="output folder (created and checked before the run)")
    run.add_argument("--t-end", type=float, default=None, metavar="T",
                     help=f"final time in s (default: {_defaults_text('t_end', '{:g}'.format)})")
    run.add_argument("--dt", type=float, default=None, metavar="DT",
                     help=f"sample period in s; T must be a multiple "
                          f"(default: {_defaults_text('dt', '{:g}'.format)})")
    run.add_argument("--M", type=int, default=None, metavar="M",
                     help=f"sensor resolution: the controller measures the PDE state at the "
                          f"M+1 points z = 0, 1/M, ..., 1; 2 <= M <= {M_MAX} "
                          f"(default: {_defaults_text('M')})")
    run.add_argument("--set", action="append", metavar="NAME=VALUE",
                     help="override an example parameter, repeatable; vectors "
                          "comma-separated (w0=1,-1); see 'sbcontrol show EXAMPLE'")
    run.add_argument("--fmu", action="store_true",
                     help="close the loop through the plant and controller FMUs (fmpy); "
                          "builds them first if missing or stale")
    run.add_argument("--fmu-dir", metavar="DIR", default=None,
                     help="with --fmu: take the FMUs from DIR (a folder holding them and "
                          "their build_info.json, or the --out folder of build_fmu.py, "
                          "whose DIR/M<M>/ is used; default fmus/build/M<M>/)")
    run.add_argument("--no-plot", action="store_true",
                     help="skip closed_loop.png (an older run's outputs in DIR are "
                          "removed before every run)")
    show = sub.add_parser("show", help="an example's parameters, defaults and bounds",
                          description="Print an example's run defaults and its parameters: "
                                      "default, bounds, unit, which FMU reads each.")
    show.add_argument("example", metavar="EXAMPLE", choices=names,
                      help=f"one of {', '.join(names)}")
    sub.add_parser("list", help="list the examples")
    return parser


def _parse_set(items, example):
    """``--set NAME=VALUE`` items -> {name: float or list}; SbcontrolError on bad items."""
    params = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise SbcontrolError(f"--set expects NAME=VALUE, got {item!r}")
        par = example.parameter(name)          # unknown name: lists the known ones
        parts = value.split(",")
        if not all(_is_number(v) for v in parts):
            choices = tuple(getattr(par, "choices", ()))     # named values of an enumeration
            if value.strip() in choices:
                params[name] = par.validate(value.strip())
                continue
            what = "a number" if not par.size else f"{par.size} comma-separated numbers"
            if choices:
                what += f" or one of {list(choices)}"
            raise SbcontrolError(f"--set {name}: {value!r} is not {what}")
        nums = [float(v) for v in parts]
        params[name] = par.validate(nums if len(nums) > 1 else nums[0])
    return params


def _check_sizes(example, values, M, t_end, dt):
    """The sample count and the size of the recorded arrays, before anything is built."""
    from sbcontrol_core.loop import sample_count
    if M < 2 or M > M_MAX:
        raise SbcontrolError(f"--M {M}: must be between 2 and {M_MAX} (the controller's "
                             f"offline matrices grow like M^2)")
    K = sample_count(t_end, dt)
    system = example.make_system(values) if example.make_system else None
    n_x = int(getattr(system, "n", 1))         # PDE components (hyperbolic: n- + n+)
    n_values = (K + 1) * n_x * (M + 1)
    if n_values > MAX_RECORDED_VALUES:
        raise SbcontrolError(
            f"the run would record {K + 1} samples x {n_x * (M + 1)} PDE values "
            f"= {n_values:.2e} numbers ({8 * n_values / 2**30:.1f} GiB); the limit is "
            f"{MAX_RECORDED_VALUES:.0e}: shorten --t-end, enlarge --dt or reduce --M")
    return K


def _check_out(path):
    """Create ``path`` and prove it writable (one probe file), before the simulation."""
    if not str(path).strip():
        raise SbcontrolError("--out needs a folder name")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SbcontrolError(f"--out {path}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".sbcontrol_probe_", dir=p)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise SbcontrolError(f"--out {path}: cannot write there "
                             f"({exc.strerror or exc})") from None


OUTPUTS = ("result.csv", "summary.json", "closed_loop.png")


def _clear_outputs(out):
    """Remove an older run's outputs from ``out``, so that none is mistaken for this run's
    however this one ends."""
    for name in OUTPUTS:
        path = Path(out) / name
        if path.is_file():
            path.unlink()


def _fmu_dir(example, M, fmu_dir):
    """Folder of the FMUs and whether they must be (re)built there."""
    from fmus import build
    if fmu_dir is None:
        folder = build.default_build_dir(M)
    else:
        root = Path(fmu_dir)
        folder = root
        if not (root / "build_info.json").exists():
            folder = root / f"M{M}"        # the --out root of build_fmu.py
        elif (root / f"M{M}").is_dir():
            folder = root / f"M{M}"
    info_path = folder / "build_info.json"
    if info_path.exists():
        entry = json.loads(info_path.read_text()).get(example.name) or {}
        if entry.get("M") not in (None, M):
            raise SbcontrolError(
                f"--fmu-dir {fmu_dir}: the {example.name} FMUs there are built for "
                f"M = {entry['M']}, not M = {M}; pass --M {entry['M']} or build with "
                f"'python build_fmu.py {example.name} --M {M} --out ROOT'")
    return folder, not build.is_fresh(example.name, folder)


def _show(example):
    lines = [f"{example.name}: {example.description}",
             f"run defaults: --t-end {example.t_end:g} s, --dt {example.dt:g} s, --M "
             f"{example.M} (controller samples at z = j/M)",
             f"extra result columns: {', '.join(example.diagnostic_names)}",
             "parameters (sbcontrol run --set NAME=VALUE; FMU parameters of the FMU that "
             "reads them, vectors as NAME[1..n]):"]
    rows = [("name", "default", "range", "unit", "read by", "description")]
    readers = {"plant": "plant FMU", "controller": "controller FMU", "both": "both FMUs"}
    for p in example.parameters:
        default = ",".join(f"{v:g}" for v in p.default) if p.size else f"{p.default:g}"
        lo = "-inf" if p.lower == -float("inf") else f"{p.lower:g}"
        hi = "inf" if p.upper == float("inf") else f"{p.upper:g}"
        choices = tuple(getattr(p, "choices", ()))
        if choices:
            rng = ", ".join(f"{i}={c}" for i, c in enumerate(choices))
        elif p.integer and p.lower == 0 and p.upper == 1:
            rng = "0 or 1"
        elif lo == "-inf" and hi == "inf":
            rng = "any" + (" integer" if p.integer else "")
        else:
            rng = f"[{lo}, {hi}]" + (" integer" if p.integer else "")
        reader = readers.get(p.target, p.target)
        if example.fmu_roles and p.target != "in-process":    # FMUs with their own interface
            roles = [r for r in ("plant", "controller") if example.fmu_role(r) is None
                     and p.target in (r, "both")]
            roles += [r.name for r in example.fmu_roles if p.name in r.parameter_names(example)]
            reader = (", ".join(f"{r} FMU" for r in roles) if roles else
                      "in-process only")
        rows.append((p.name + (f"[{p.size}]" if p.size else ""), default, rng, p.unit,
                     reader, p.description))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[5])
    print("\n".join(lines))


def _summary_line(info, out):
    s = info["settings"]
    dt = s["dt"]
    changed = "".join(f", {c}" for c in info.get("changed_parameters", ()))
    head = (f"{info['example']} ({s['mode']}, dt = {dt * 1e3:g} ms, M = {s['M']}{changed}): "
            f"t = 0..{info['t_end']:g} s")
    errors = [k for k in ("e_y", "e_exact") if f"final_{k}" in info]
    if errors:                           # the example's own error diagnostic says most
        state = f"|{errors[0]}(T)| = {info['final_' + errors[0]]:.3e}"
    elif "final_tracking_error" in info:
        state = f"|w(T) - w_r(T)| = {info['final_tracking_error']:.3e}"
    else:
        state = f"|w(T)| = {info['final_w_norm']:.3e}"
    if s["mode"] == "fmu":
        timing = (f"controller FMU set inputs + get u "
                  f"{1e6 * info['controller_fmu_set_get_time_per_step_s']:.1f} us/step")
    else:
        timing = f"controller {1e6 * info['controller_time_per_evaluation_s']:.1f} us/eval"
    return (f"{head}, {state}, x_inf(T) = {info['final_x_inf']:.3e}, "
            f"max|u| = {info['max_abs_u']:.3g}; wall {info['wall_time_s']:.2f} s, {timing} "
            f"-> {out}")


def _run(args):
    from .results import write_results
    example = get_example(args.example)
    params = _parse_set(args.set, example)
    values = resolve_parameters(example, params)
    M = args.M if args.M is not None else example.M
    t_end = example.t_end if args.t_end is None else args.t_end
    dt = example.dt if args.dt is None else args.dt
    _check_sizes(example, values, M, t_end, dt)
    if args.fmu_dir is not None and not args.fmu:
        raise SbcontrolError("--fmu-dir needs --fmu")
    if args.fmu:
        folder, build = _fmu_dir(example, M, args.fmu_dir)
    _check_out(args.out)
    _clear_outputs(args.out)
    from sbcontrol_core.loop import ClosedLoopAborted
    stopped = None
    try:
        if args.fmu:
            from .cosim import run_fmu_closed_loop
            if build:
                print(f"sbcontrol: building the {example.name} FMUs for M = {M} into "
                      f"{folder} (once; takes a while) ...", file=sys.stderr, flush=True)
            result = run_fmu_closed_loop(example, t_end=t_end, dt=dt, M=M, params=params,
                                         progress=progress_bar, fmu_dir=folder)
        else:
            from sbcontrol_core.loop import run_closed_loop
            result = run_closed_loop(example, t_end=t_end, dt=dt, M=M, params=params,
                                     progress=progress_bar)
    except ClosedLoopAborted as exc:
        if not exc.settings:                 # the FMU loop does not fill them in
            exc.settings = {"t_end": float(t_end), "dt": float(dt), "M": int(M),
                            "params": values, "mode": "fmu" if args.fmu else "in-process"}
        result, stopped = exc.result, str(exc)
        if result.time.size == 0:
            print(f"sbcontrol: {stopped}; nothing to write", file=sys.stderr)
            return EXIT_DIVERGED
    info = write_results(result, args.out, plot=not args.no_plot, stopped=stopped)
    print(_summary_line(info, args.out), flush=True)
    if info["status"] != "ok":
        what = "the closed loop diverged: " if info["status"] == "diverged" else ""
        print(f"sbcontrol: {what}{info['status_message']}; the {info['samples']} samples "
              f"computed are in {args.out}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def main(argv=None):
    """Entry point of ``sbcontrol``; returns the exit status."""
    argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    args = build_parser().parse_args(argv)
    try:
        if args.command == "list":
            for name in example_names():
                print(f"{name:26s} {get_example(name).description}")
            return EXIT_OK
        if args.command == "show":
            _show(get_example(args.example))
            return EXIT_OK
        return _run(args)
    except SbcontrolError as exc:
        print(f"sbcontrol: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
