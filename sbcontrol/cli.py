"""Command line: ``sbcontrol run EXAMPLE [--t-end T] [--dt DT] [--M M] --out DIR``."""
from __future__ import annotations

import argparse
import sys

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import example_names, get_example

__all__ = ["main", "progress_bar"]


def progress_bar(total, label):
    """A tqdm bar on stderr (shown after 2 s) for the closed loops' ``progress``."""
    from tqdm import tqdm
    return tqdm(total=total, desc=label, unit="sample", delay=2.0, leave=False)


def _parse_set(items):
    params = {}
    for item in items or ():
        if "=" not in item:
            raise SbcontrolError(f"--set expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        try:
            parts = [float(v) for v in value.split(",")]
        except ValueError:          # a named choice, e.g. feedback=state
            params[name.strip()] = value.strip()
            continue
        params[name.strip()] = parts if len(parts) > 1 else parts[0]
    return params


def build_parser():
    parser = argparse.ArgumentParser(prog="sbcontrol", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the closed loop of an example")
    run.add_argument("example", choices=example_names())
    run.add_argument("--t-end", type=float, default=None, help="final time (s)")
    run.add_argument("--dt", type=float, default=None, help="sample period (s)")
    run.add_argument("--M", type=int, default=None,
                     help="PDE samples z_j = j/M seen by the controller "
                          "(default: the example's M)")
    run.add_argument("--set", action="append", metavar="NAME=VALUE",
                     help="override an example parameter (vectors comma-separated)")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--fmu", action="store_true",
                     help="close the loop through the plant and controller FMUs (fmpy)")
    run.add_argument("--no-plot", action="store_true", help="skip closed_loop.png")
    sub.add_parser("list", help="list the examples")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        if args.command == "list":
            for name in example_names():
                print(f"{name:26s} {get_example(name).description}")
            return 0
        example = get_example(args.example)
        params = _parse_set(args.set)
        M = args.M if args.M is not None else example.M
        if args.fmu:
            from .cosim import run_fmu_closed_loop
            result = run_fmu_closed_loop(example, t_end=args.t_end, dt=args.dt, M=M,
                                         params=params, progress=progress_bar)
        else:
            from sbcontrol_core.loop import run_closed_loop
            result = run_closed_loop(example, t_end=args.t_end, dt=args.dt, M=M,
                                     params=params, progress=progress_bar)
        from .results import write_results
        info = write_results(result, args.out, plot=not args.no_plot)
    except SbcontrolError as exc:
        print(f"sbcontrol: error: {exc}", file=sys.stderr)
        return 2
    print(f"{info['example']}: t_end={info['t_end']:g} s, |w(T)|={info['final_w_norm']:.3e}, "
          f"x_inf(T)={info['final_x_inf']:.3e}, max|u|={info['max_abs_u']:.3g}, "
          f"wall {info['wall_time_s']:.2f} s, controller "
          f"{1e6 * info['controller_time_per_evaluation_s']:.1f} us/eval -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
