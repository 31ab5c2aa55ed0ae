"""Command line of sbcontrol: close the sampled loop of a paper example and write its results.

    sbcontrol list                      the examples
    sbcontrol show EXAMPLE              its parameters (defaults, ranges, units, which FMU reads them)
    sbcontrol run EXAMPLE --out DIR     result.csv, summary.json, closed_loop.{png,pdf,svg} in DIR
    sbcontrol sweep EXAMPLE --out DIR   many runs (grids, model error): sweep.csv, sweep.png

Exit status: 0 success; 2 bad input (nothing simulated, DIR unchanged); 3 the loop
diverged or stopped mid-run (the rows computed so far are written); 130 interrupted
(Ctrl-C; the rows computed so far are written); 1 an unexpected error.
"""
from __future__ import annotations

import argparse
import difflib
import os
import shutil
import signal
import sys
import tempfile
import warnings
from contextlib import contextmanager
from pathlib import Path

# Only light modules here (numpy at most): `sbcontrol --help`, `list`, `show` and input
# errors must not pay for scipy, numba or matplotlib (tests/test_cli_startup.py); the
# numerics are imported when a run starts.
from fmus.build import M_MAX      # the one limit of M, shared with build_fmu.py
from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import example_names, get_example, resolve_parameters

from .results import FIGURE_STEMS, FORMATS

__all__ = ["main", "progress_bar", "build_parser", "command", "M_MAX", "MAX_RECORDED_VALUES",
           "EXIT_OK", "EXIT_USAGE", "EXIT_DIVERGED", "EXIT_INTERRUPTED", "FORMATS", "OUTPUTS",
           "parse_set", "resolve_fmu_dir"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

# result arrays hold (samples) x (PDE components) x (M + 1) doubles: 1e8 values = 0.8 GB
MAX_RECORDED_VALUES = 100_000_000
# every file a run writes in DIR (an older run's are replaced or removed when a run ends)
OUTPUTS = ("result.csv", "summary.json") + tuple(
    f"{stem}.{fmt}" for stem in FIGURE_STEMS for fmt in FORMATS)
LOCK_NAME = ".sbcontrol.lock"
_TMP_PREFIX = ".sbcontrol-run-"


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


def _near(word, choices):
    """' (did you mean 'x'?)' for the closest of ``choices``, or ''."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


_NUMERIC_OPTIONS = ("--t-end", "--dt", "--M")


def _join_negative_values(argv):
    """``--dt -1e-3`` -> ``--dt=-1e-3``: argparse reads ``-1e-3`` as an option otherwise
    (it only recognises negative numbers like ``-1`` or ``-0.5``)."""
    out = []
    for arg in argv:
        if out and out[-1] in _NUMERIC_OPTIONS and arg.startswith("-") and _is_number(arg):
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


class _Parser(argparse.ArgumentParser):
    """argparse with a near-miss suggestion for a mistyped subcommand."""

    def error(self, message):
        if "invalid choice:" in message:
            word = message.split("invalid choice:", 1)[1].split("'")[1]
            message += _near(word, COMMANDS)
        super().error(message)


def _example_name(text):
    """argparse type of EXAMPLE: a registered name, else the near miss."""
    names = example_names()
    if text in names:
        return text
    raise argparse.ArgumentTypeError(f"unknown example {text!r}{_near(text, names)} "
                                     f"(the examples: sbcontrol list)")


def _formats(text):
    """argparse type of --format: 'png,pdf' -> ('png', 'pdf')."""
    items = tuple(dict.fromkeys(s.strip().lower() for s in text.split(",") if s.strip()))
    bad = [s for s in items if s not in FORMATS]
    if bad or not items:
        raise argparse.ArgumentTypeError(
            f"{text!r}: give a comma-separated subset of {','.join(FORMATS)}"
            + (_near(bad[0], FORMATS) if bad else ""))
    return items


def _defaults_text(attr, fmt=str):
    groups = {}
    for name in example_names():
        groups.setdefault(fmt(getattr(get_example(name), attr)), []).append(name)
    return "; ".join(f"{v} for {', '.join(names)}" for v, names in groups.items())


# --------------------------------------------------------------------------- commands
# One table: a subcommand is added by one decorated function (its arguments) and its
# handler, nothing else (the help, the usage line and the dispatch follow from it).
COMMANDS = {}


def command(name, help, description=None):
    """Register ``sbcontrol NAME``: decorate ``add_arguments(parser)``, which returns the
    handler ``handler(args) -> exit status``."""
    def register(add_arguments):
        COMMANDS[name] = (help, description or help, add_arguments)
        return add_arguments
    return register


@command("run", "run the closed loop of an example",
         "Close the sampled loop (zero-order hold) of EXAMPLE and write DIR/result.csv, "
         "DIR/summary.json and the figure DIR/closed_loop.{png,pdf,svg}. The files are "
         "written to a temporary folder in DIR and moved into place when the run ends, so "
         "an older run's results are replaced only then; one run at a time per DIR.")
def _run_arguments(run):
    names = example_names()
    run.add_argument("example", metavar="EXAMPLE", type=_example_name,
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
    run.add_argument("--plant-set", action="append", metavar="NAME=VALUE",
                     help="override a physical parameter for the plant only (model error: "
                          "the controller keeps its value), repeatable; 'sbcontrol show "
                          "EXAMPLE' lists which parameters are physical")
    run.add_argument("--fmu", action="store_true",
                     help="close the loop through the plant and controller FMUs (fmpy); "
                          "builds them first into the default folder if missing or stale")
    run.add_argument("--fmu-dir", metavar="DIR", default=None,
                     help="with --fmu: take the FMUs from DIR (a folder holding them and "
                          "their build_info.json, or the --out folder of build_fmu.py, "
                          "whose DIR/M<M>/ is used; default fmus/build/M<M>/); DIR must "
                          "exist unless --build is given")
    run.add_argument("--build", action="store_true",
                     help="with --fmu-dir: create DIR and build the FMUs there if missing")
    run.add_argument("--format", type=_formats, default=FORMATS, metavar="FMT[,FMT]",
                     help=f"figure formats, comma-separated (default: {','.join(FORMATS)}; "
                          f"PNG at 300 dpi)")
    run.add_argument("--no-plot", action="store_true", help="write no figure")
    return _run


@command("sweep", "many closed-loop runs over grids and random model errors",
         "Run the closed loop of EXAMPLE for every point of the grids (their Cartesian "
         "product) times every random sample, in worker processes or on a Dask cluster; "
         "write DIR/sweep.csv (one row per run), DIR/sweep.json and DIR/sweep.png. "
         "Rerunning the same command resumes: runs already in DIR/sweep.csv are skipped. "
         "See docs/sweeps.md.")
def _sweep_arguments(sw):
    sw.add_argument("example", metavar="EXAMPLE", type=_example_name,
                    help=f"one of {', '.join(example_names())}")
    sw.add_argument("--out", required=True, metavar="DIR", help="output folder")
    sw.add_argument("--grid", action="append", metavar="NAME=START:STOP:COUNT",
                    help="COUNT equally spaced values of a parameter for plant and "
                         "controller alike (START:STOP:COUNT, or a list v1,v2,...), or of "
                         "the loop's dt or M; repeatable")
    sw.add_argument("--plant-grid", action="append", metavar="NAME=START:STOP:COUNT",
                    help="as --grid, for a physical parameter of the plant only (model error)")
    sw.add_argument("--plant-random", action="append", metavar="NAME=REL",
                    help="plant only: the controller's value times 1 + U(-REL, REL), a new "
                         "draw per sample (--samples, --seed), repeatable")
    sw.add_argument("--samples", type=int, default=None, metavar="N",
                    help="random samples per grid point (needs --plant-random; default 10)")
    sw.add_argument("--seed", type=int, default=0, metavar="S",
                    help="seed of the random samples (default 0)")
    sw.add_argument("--t-end", type=float, default=None, metavar="T", help="as for run")
    sw.add_argument("--dt", type=float, default=None, metavar="DT", help="as for run")
    sw.add_argument("--M", type=int, default=None, metavar="M", help="as for run")
    sw.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help="fixed parameter override of every run, as for run")
    sw.add_argument("--plant-set", action="append", metavar="NAME=VALUE",
                    help="fixed plant-only override of every run, as for run")
    sw.add_argument("--fmu", action="store_true", help="every run through the FMUs")
    sw.add_argument("--fmu-dir", metavar="DIR", default=None, help="as for run")
    sw.add_argument("--workers", type=int, default=None, metavar="N",
                    help=f"local worker processes (default: the core count, "
                         f"{os.cpu_count()} here)")
    sw.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="send the runs to this Dask distributed scheduler (e.g. "
                         "tcp://host:8786; needs pip install \".[cluster]\") instead")
    sw.add_argument("--keep-runs", action="store_true",
                    help="keep each run's result.csv and summary.json in DIR/runs/NNNN/")
    sw.add_argument("--no-plot", action="store_true", help="skip sweep.png")

    def run(args):
        from .sweep import sweep_command
        return sweep_command(args)
    return run


@command("show", "an example's parameters, defaults and ranges",
         "Print an example's run defaults, its result columns and its parameters: "
         "default, range, unit, which FMU reads each.")
def _show_arguments(show):
    show.add_argument("example", metavar="EXAMPLE", type=_example_name,
                      help=f"one of {', '.join(example_names())}")
    return lambda args: _show(get_example(args.example))


@command("list", "list the examples")
def _list_arguments(parser):
    def run(args):
        for name in example_names():
            print(f"{name:26s} {get_example(name).description}")
        return EXIT_OK
    return run


def build_parser():
    """The argparse parser of ``sbcontrol`` (its subcommands from :data:`COMMANDS`)."""
    doc = __doc__.split("\n\n")
    parser = _Parser(prog="sbcontrol", description=doc[0] + "\n\n" + doc[1],
                     epilog=doc[-1].strip(), formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)
    usages = []
    for name, (help_, description, add_arguments) in COMMANDS.items():
        p = sub.add_parser(name, prog=f"sbcontrol {name}", help=help_,
                           description=description, epilog=doc[-1].strip())
        p.set_defaults(handler=add_arguments(p))
        usages.append(p.format_usage().removeprefix("usage: ").strip())
    parser.usage = "\n       ".join(usages)         # the synopsis of every command
    return parser


# --------------------------------------------------------------------------- checks
def parse_set(items, example, option="--set"):
    """``--set NAME=VALUE`` items -> {name: float or list}; SbcontrolError on bad items."""
    params = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise SbcontrolError(f"{option} expects NAME=VALUE, got {item!r}")
        known = [p.name for p in example.parameters]
        if name not in known:
            try:
                example.parameter(name)          # its message lists the known names
            except SbcontrolError as exc:
                raise SbcontrolError(f"{option} {name}: {exc}{_near(name, known)}") from None
        par = example.parameter(name)
        parts = value.split(",")
        if not all(_is_number(v) for v in parts):
            choices = tuple(getattr(par, "choices", ()))     # named values of an enumeration
            if value.strip() in choices:
                params[name] = par.validate(value.strip())
                continue
            what = "a number" if not par.size else f"{par.size} comma-separated numbers"
            if choices:
                what += f" or one of {list(choices)}"
            raise SbcontrolError(f"{option} {name}: {value!r} is not {what}")
        nums = [float(v) for v in parts]
        try:
            params[name] = par.validate(nums if len(nums) > 1 else nums[0])
        except SbcontrolError as exc:
            raise SbcontrolError(f"{option} {name}: {exc}{_range_note(par)}") from None
    return params


def _range_note(par):
    unit = f", unit {par.unit}" if par.unit and par.unit != "1" else ""
    return f" ({par.name}: {par.description}{unit})"


# PDE components assumed before an example's system is built (the registered examples have
# at most 8, rope-transport; tests/test_cli_input.py checks that every one stays below)
N_X_BOUND = 16


def _check_sizes(example, values, M, t_end, dt):
    """The sample count and the size of the recorded arrays, before anything is built."""
    from sbcontrol_core.loop import sample_count
    if M < 2 or M > M_MAX:
        raise SbcontrolError(f"--M {M}: must be between 2 and {M_MAX} (the controller's "
                             f"offline matrices grow like M^2)")
    K = sample_count(t_end, dt)
    n_x_max = N_X_BOUND
    if (K + 1) * n_x_max * (M + 1) <= MAX_RECORDED_VALUES:
        return K                               # small enough whatever the example
    if example.make_system is None:            # no system to ask: the bound of the examples
        n_x = n_x_max
    else:
        n_x = int(example.make_system(values).n_x)    # the System protocol (base.System)
    n_values = (K + 1) * n_x * (M + 1)
    if n_values > MAX_RECORDED_VALUES:
        raise SbcontrolError(
            f"the run would record {K + 1} samples x {n_x * (M + 1)} PDE values "
            f"= {n_values:.2e} numbers ({8 * n_values / 2**30:.1f} GiB); the limit is "
            f"{MAX_RECORDED_VALUES:.0e}: shorten --t-end, enlarge --dt or reduce --M")
    return K


def _prepare_out(path):
    """Create ``path``, prove it writable and lock it for this run (one run per folder).

    Returns the open lock file (kept open until the run ends; the lock dies with the
    process).  Leftover temporary folders of a killed run are removed.
    """
    if not str(path).strip():
        raise SbcontrolError("--out needs a folder name")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SbcontrolError(f"--out {path}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        lock = open(p / LOCK_NAME, "a+")
    except OSError as exc:
        raise SbcontrolError(f"--out {path}: cannot write there "
                             f"({exc.strerror or exc})") from None
    try:
        import fcntl
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except ImportError:                        # pragma: no cover - not POSIX
        pass
    except OSError:
        lock.seek(0)
        owner = lock.read().strip()
        lock.close()
        raise SbcontrolError(f"--out {path}: another sbcontrol run is writing there"
                             f"{f' (pid {owner})' if owner else ''}; wait for it or "
                             f"choose another folder") from None
    lock.seek(0)
    lock.truncate()
    lock.write(str(os.getpid()))
    lock.flush()
    for old in p.glob(_TMP_PREFIX + "*"):      # a killed run's leftovers (we hold the lock)
        shutil.rmtree(old, ignore_errors=True)
    return lock


def _publish(tmp, out):
    """Move every file this run wrote in ``tmp`` into ``out`` (also figures an example
    writes of its own) and remove an older run's :data:`OUTPUTS` that this run did not
    write."""
    written = {p.name for p in Path(tmp).iterdir() if p.is_file()}
    for name in written:
        os.replace(Path(tmp) / name, Path(out) / name)
    from .rope_figures import FILES as example_figures     # rope-transport's own figures
    for name in (set(OUTPUTS) | set(example_figures)) - written:
        if (Path(out) / name).is_file():
            (Path(out) / name).unlink()
    shutil.rmtree(tmp, ignore_errors=True)


def resolve_fmu_dir(example, M, fmu_dir, build_ok):
    """Folder of the FMUs and whether they must be (re)built there."""
    import json
    from fmus import build
    if fmu_dir is None:
        folder = build.default_build_dir(M)
    else:
        root = Path(fmu_dir)
        if not root.is_dir():
            if root.exists():
                raise SbcontrolError(f"--fmu-dir {fmu_dir}: is not a folder")
            if not build_ok:
                raise SbcontrolError(f"--fmu-dir {fmu_dir}: no such folder; pass --build to "
                                     f"build the FMUs there, or build them with "
                                     f"'python build_fmu.py {example.name} --M {M} --out "
                                     f"{fmu_dir}'")
        folder = root
        below = build.default_build_dir(M, root)      # the --out root of build_fmu.py
        if not (root / "build_info.json").exists() or below.is_dir():
            folder = below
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
             f"{example.M} (controller samples at z = j/M)"]
    info = example.diagnostic_info
    if info:
        lines.append("extra result columns (kind, unit): " + "; ".join(
            f"{d.name} ({d.kind}{', ' + d.unit if d.unit not in ('', '1') else ''})"
            + (f" {d.description}" if d.description else "") for d in info))
    else:
        lines.append(f"extra result columns: {', '.join(example.diagnostic_names)}")
    lines.append("parameters (sbcontrol run --set NAME=VALUE; FMU parameters of the FMU that "
                 "reads them, vectors as NAME[1..n]); model: 'physical' may differ between "
                 "plant and controller (--plant-set), 'plant' / 'controller' only the one reads "
                 "it, 'shared' both read it and must agree:")
    rows = [("name", "default", "range", "unit", "model", "read by", "description")]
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
        model = "physical" if p.physical else {"plant": "plant", "controller": "controller",
                                                "in-process": "controller"}.get(p.target,
                                                                                "shared")
        rows.append((p.name + (f"[{p.size}]" if p.size else ""), default, rng, p.unit,
                     model, reader, p.description))
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[6])
    print("\n".join(lines))
    return EXIT_OK


def _summary_line(info, out):
    s = info["settings"]
    dt = s["dt"]
    changed = "".join(f", {c}" for c in info.get("changed_parameters", ()))
    head = (f"{info['example']} ({s['mode']}, dt = {dt * 1e3:g} ms, M = {s['M']}{changed}): "
            f"t = 0..{info['t_end']:g} s")
    if "final_tracking_error" in info:
        state = f"|w(T) - w_r(T)| = {info['final_tracking_error']:.3e}"
    else:
        state = f"|w(T)| = {info['final_w_norm']:.3e}"
    if "final_error" in info:            # the example's own error diagnostic
        state += f", |{info['error_diagnostic']}(T)| = {info['final_error']:.3e}"
    if s["mode"] == "fmu":
        timing = (f"controller FMU set inputs + get u "
                  f"{1e6 * info['controller_fmu_set_get_time_per_step_s']:.1f} us/step")
    else:
        timing = f"controller {1e6 * info['controller_time_per_evaluation_s']:.1f} us/eval"
    return (f"{head}, {state}, x_inf(T) = {info['final_x_inf']:.3e}, "
            f"max|u| = {info['max_abs_u']:.3g}; wall {info['wall_time_s']:.2f} s, {timing} "
            f"-> {out}")


# --------------------------------------------------------------------------- Ctrl-C
class _Interrupt:
    """SIGINT during a run: remember it and raise KeyboardInterrupt where Python runs.

    Inside an FMU the KeyboardInterrupt lands in the FMU's own Python code, which turns
    it into an FMI error status (or swallows it); the flag makes the run end as
    interrupted all the same: the loop's next sample raises it again (``check``).
    """

    def __init__(self):
        self.requested = False

    def __call__(self, signum, frame):
        self.requested = True
        raise KeyboardInterrupt

    def check(self):
        if self.requested:
            raise KeyboardInterrupt


@contextmanager
def _sigint_guard():
    """Restore the SIGINT handler of the caller when the run ends (a run installs its
    :class:`_Interrupt` for the loop and ignores SIGINT while it writes the results)."""
    try:
        old = signal.getsignal(signal.SIGINT)
        signal.signal(signal.SIGINT, old)
    except ValueError:                         # not the main thread (run from a thread)
        yield False
        return
    try:
        yield True
    finally:
        signal.signal(signal.SIGINT, old)


def _checked_progress(flag, factory):
    """``progress`` factory of the loops whose bar's ``update`` ends an interrupted run."""
    def make(total, label):
        bar = factory(total, label)

        class Bar:
            def update(self, n):
                flag.check()
                bar.update(n)

            def close(self):
                bar.close()
        return Bar()
    return make


# --------------------------------------------------------------------------- run
def _run(args):
    example = get_example(args.example)
    params = parse_set(args.set, example)
    values = resolve_parameters(example, params)
    from sbcontrol_core.examples import plant_parameters
    plant_params = parse_set(args.plant_set, example, "--plant-set")
    plant_parameters(example, values, plant_params)      # rejects a non-physical name
    M = args.M if args.M is not None else example.M
    t_end = example.t_end if args.t_end is None else args.t_end
    dt = example.dt if args.dt is None else args.dt
    if args.fmu_dir is not None and not args.fmu:
        raise SbcontrolError("--fmu-dir needs --fmu")
    if args.build and args.fmu_dir is None:
        raise SbcontrolError("--build needs --fmu-dir (the default folder is built anyway)")
    _check_sizes(example, values, M, t_end, dt)
    if args.fmu:
        folder, build = resolve_fmu_dir(example, M, args.fmu_dir, args.build)
    lock = _prepare_out(args.out)
    tmp = tempfile.mkdtemp(prefix=_TMP_PREFIX, dir=args.out)
    try:
        with _sigint_guard() as main_thread:
            return _run_locked(args, example, params, values, M, t_end, dt, tmp,
                               (folder, build) if args.fmu else None, main_thread,
                               plant_params)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        lock.close()


def _run_locked(args, example, params, values, M, t_end, dt, tmp, fmus, main_thread,
                plant_params=None):
    from sbcontrol_core.examples import plant_parameters
    from sbcontrol_core.loop import ClosedLoopAborted, ClosedLoopDiverged
    flag = _Interrupt()
    if main_thread:
        signal.signal(signal.SIGINT, flag)
    progress = _checked_progress(flag, progress_bar)
    stopped = status = None
    settings = {"t_end": float(t_end), "dt": float(dt), "M": int(M), "params": values,
                "plant_params": plant_parameters(example, values, plant_params),
                "mode": "fmu" if args.fmu else "in-process"}
    with warnings.catch_warnings(record=True) as caught:   # the filters as they are
        import numpy as np
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                if args.fmu:
                    from .cosim import run_fmu_closed_loop
                    folder, build = fmus
                    if build:
                        print(f"sbcontrol: building the {example.name} FMUs for M = {M} into "
                              f"{folder} (once; takes a while) ...", file=sys.stderr,
                              flush=True)
                    result = run_fmu_closed_loop(example, t_end=t_end, dt=dt, M=M,
                                                 params=params, progress=progress,
                                                 fmu_dir=folder, plant_params=plant_params)
                else:
                    from sbcontrol_core.loop import run_closed_loop
                    result = run_closed_loop(example, t_end=t_end, dt=dt, M=M, params=params,
                                             progress=progress, plant_params=plant_params)
                flag.check()
        except KeyboardInterrupt as exc:
            recorder = getattr(exc, "recorder", None)
            result = recorder.result(settings) if recorder is not None else None
            status = "interrupted"
        except ClosedLoopAborted as exc:
            if not exc.settings:                 # the FMU loop does not fill them in
                exc.settings = settings
            result = exc.result
            if flag.requested:                   # the FMU turned Ctrl-C into an error
                status = "interrupted"
            elif isinstance(exc, ClosedLoopDiverged):
                status, stopped = "diverged", str(exc)
            else:
                stopped = str(exc)
        except Exception:
            if not flag.requested:               # e.g. Ctrl-C while an FMU instantiates
                raise
            result, status = None, "interrupted"
        if main_thread:                          # writing the results is not interrupted
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    _report_warnings(caught)
    if status == "interrupted":
        return _interrupted(result, args, tmp)
    if result.time.size == 0:
        print(f"sbcontrol: {stopped}; nothing written ({args.out} unchanged)",
              file=sys.stderr)
        return EXIT_DIVERGED
    from .results import write_results
    info = write_results(result, tmp, plot=not args.no_plot, stopped=stopped,
                         formats=args.format, status=status)
    _publish(tmp, args.out)
    print(_summary_line(info, args.out), flush=True)
    if info["status"] != "ok":
        what = "the closed loop diverged: " if info["status"] == "diverged" and \
            not info["status_message"].startswith("closed loop") else ""
        print(f"sbcontrol: {what}{info['status_message']}; the {info['samples']} samples "
              f"computed are in {args.out}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def _interrupted(result, args, tmp):
    """Ctrl-C: the rows so far to DIR (no figure: the run ends now), one line, 130."""
    if result is None or result.time.size == 0:
        print(f"sbcontrol: interrupted before the first sample; nothing written "
              f"({args.out} unchanged)", file=sys.stderr)
        return EXIT_INTERRUPTED
    from .results import write_results
    t = float(result.time[-1])
    info = write_results(result, tmp, plot=False, status="interrupted",
                         stopped=f"interrupted (Ctrl-C) after {result.time.size} samples, "
                                 f"t = 0..{t:g} s")
    _publish(tmp, args.out)
    print(f"sbcontrol: interrupted at t = {t:g} s; the {info['samples']} samples computed "
          f"are in {args.out} (no figure)", file=sys.stderr)
    return EXIT_INTERRUPTED


def _report_warnings(caught):
    """One line per distinct warning of the run (numpy's floating-point ones are silenced:
    the loop reports a non-finite or unbounded state itself)."""
    seen = set()
    for w in caught or ():
        text = f"{w.category.__name__}: {w.message}".splitlines()[0]
        if text not in seen:
            seen.add(text)
            print(f"sbcontrol: warning: {text}", file=sys.stderr)


def main(argv=None):
    """Entry point of ``sbcontrol``; returns the exit status."""
    entry_point = argv is None
    argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except SbcontrolError as exc:
        print(f"sbcontrol: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:                   # outside a run (e.g. loading an example)
        print("sbcontrol: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:                     # `sbcontrol show X | head`: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    finally:
        if entry_point:
            # the process ends now: its objects need no last garbage collection, which
            # takes ~1 s after scipy is loaded (measured: exit 0.9 s -> 0.1 s), so that
            # Ctrl-C ends a run within a second
            import gc
            gc.freeze()


if __name__ == "__main__":
    sys.exit(main())
