#!/usr/bin/env python
"""Build the sbcontrol FMUs, one per FMU role of an example (FMI 2.0 co-simulation, pythonfmu).

    python build_fmu.py                      # every example at its default M (sbcontrol show)
    python build_fmu.py csl2024 --M 30 60    # selected examples and sample counts
    python build_fmu.py --fmi3               # also the FMI 3.0 variants (pythonfmu3)
    python build_fmu.py --out ROOT           # ROOT/M<M>/ instead of fmus/build/M<M>/

``--out ROOT`` is a root: the FMUs of each M go to ``ROOT/M<M>/`` (one folder per M, as
several M may be built at once); ``sbcontrol run EXAMPLE --fmu --fmu-dir ROOT`` uses them.

Output (default ``fmus/build/M<M>/``):
    <example>_plant.fmu, <example>_controller.fmu   FMI 2.0 CS
    fmi3/<example>_plant_me.fmu, fmi3/<example>_plant_cs.fmu,
    fmi3/<example>_controller_cs.fmu                 FMI 3.0 (with --fmi3)
    <example>_<role>.fmu, fmi3/<example>_<role>_cs.fmu  extra roles an example declares
                                                     (Example.fmu_roles, e.g. signals)
    build_info.json                                  source hash per example
The modelDescription.xml files are reproducible (no date, content-derived GUID).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _check_out_root(root):
    """The output root exists as a folder or can be created, and is writable."""
    import tempfile
    p = Path(root)
    if p.exists() and not p.is_dir():
        return f"--out {root}: exists and is not a folder"
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".build_fmu_probe_", dir=p)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        return f"--out {root}: cannot write there ({exc.strerror or exc})"
    return None


def _missing_dependencies(fmi3, validate):
    """Names of the packages the requested build needs and that are not installed."""
    from importlib.util import find_spec
    wanted = ["pythonfmu"] + (["pythonfmu3"] if fmi3 else []) + (["fmpy"] if validate else [])
    return [name for name in wanted if find_spec(name) is None]


def main(argv=None):
    """Build the FMUs; every argument and dependency is checked before anything is built.
    Returns the exit status (0, 1 when --validate found problems, 2 bad input, 130 Ctrl-C)."""
    from sbcontrol_core.examples import get_example

    from fmus import build
    from fmus.build import M_MAX

    available = build.available_examples()
    parser = argparse.ArgumentParser(prog="build_fmu.py", description=__doc__.split("\n\n")[0],
                                     epilog=__doc__.split("\n\n")[2].replace("``", ""))
    parser.add_argument("examples", nargs="*", help=f"examples (default: all of {available})")
    parser.add_argument("--M", type=int, nargs="+", default=None,
                        help="sensor resolution: the FMUs exchange the PDE state at the M+1 "
                             f"points z = j/M, 2 <= M <= {M_MAX} (default: each example's "
                             "own M, the one 'sbcontrol run --fmu' uses)")
    parser.add_argument("--out", default=None, metavar="ROOT",
                        help="output root: the FMUs go to ROOT/M<M>/ (default fmus/build)")
    parser.add_argument("--fmi3", action="store_true", help="also build the FMI 3.0 FMUs")
    parser.add_argument("--validate", action="store_true", help="run fmpy validate on each FMU")
    args = parser.parse_args(argv)
    names = args.examples or available
    unknown = [n for n in names if n not in available]
    if unknown:
        parser.error(f"unknown or unavailable examples {unknown}; available: {available}")
    bad = [M for M in args.M or () if not 2 <= M <= M_MAX]
    if bad:
        parser.error(f"--M {bad}: must be between 2 and {M_MAX}")
    missing = _missing_dependencies(args.fmi3, args.validate)
    if missing:
        parser.error(f"missing packages {missing}: install them first (python -m pip install "
                     f"{' '.join(missing)}; pythonfmu3 and the hosts: pip install -e '.[hosts]')")
    if args.out is not None:
        problem = _check_out_root(args.out)
        if problem:
            parser.error(problem)
    jobs = [(M, name) for name in names for M in (args.M or [get_example(name).M])]
    try:
        return _build(jobs, args, build)
    except KeyboardInterrupt:
        print("build_fmu.py: interrupted; the FMUs of the interrupted example are stale "
              "(rebuilt by the next build or 'sbcontrol run --fmu')", file=sys.stderr)
        return 130


def _build(jobs, args, build):
    problems = 0
    folders = {}
    for M, name in sorted(jobs):
        out_dir = build.default_build_dir(M, args.out)
        paths = dict(build.build_example(name, M, out_dir))
        if args.fmi3:
            paths.update(build.build_example(name, M, out_dir / "fmi3", fmi=3))
        for role, path in paths.items():
            line = f"{name:18s} M={M:<4d} {role:14s} {path}"
            if args.validate:
                from fmpy.validation import validate_fmu
                found = validate_fmu(str(path))
                problems += len(found)
                line += "  valid" if not found else f"  PROBLEMS: {found}"
            print(line, flush=True)
        folders[M] = out_dir
    for M, out_dir in folders.items():
        print(f"FMUs for M = {M} are in {out_dir}/")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
