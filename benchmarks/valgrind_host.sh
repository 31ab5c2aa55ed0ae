#!/bin/sh
# By-hand check of issue 8 (too slow for CI, ~5-10 min): valgrind memcheck on an fmpy host
# script (FMU2Slave loop of the csl2024 plant + controller with the native binary, free,
# remove the unzip folders, exit). Prints the ERROR SUMMARY and the invalid reads/writes
# whose stack passes through the native binary (fmi2_cs.c, sbc_native.c); there should be none.
# Uses of uninitialised values are counted too (valgrind flags digits of ints that CPython
# 3.11's PyLong_FromString made as uninitialised; VALGRIND_FLAGS=--track-origins=yes shows it).
# Measured 2026-12-15 (valgrind 3.19, CPython 3.11.7, PYTHONMALLOC=malloc, 5 min): exit 0;
# invalid read/write/free: 4 contexts (strncmp in ld.so's rpath expansion during dlopen of
# extension modules), 0 through the native binary; uninitialised-value uses: 96 contexts,
# 18 through the native binary (take_description reading ints that PyLong_FromString made:
# origin _PyLong_New, the same class as the 78 in pure-Python frames).
# Again 2026-12-25 with the shared buffers (the binary's own per-step get/set/doStep paths):
# exit 0; invalid read/write/free 4 contexts (ld.so), 0 through the native binary;
# uninitialised-value uses 89 contexts, 10 through the binary (the same description ints).
#   sh benchmarks/valgrind_host.sh [FMU_DIR] [SUPP]
# FMU_DIR holds csl2024_plant.fmu and csl2024_controller.fmu (default: built into a temp
# folder); SUPP is an optional suppression file, e.g. CPython's Misc/valgrind-python.supp.
set -e
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
FMU_DIR=${1:-}
if [ -z "$FMU_DIR" ]; then
    OUT=$(mktemp -d)
    python build_fmu.py csl2024 --out "$OUT" >/dev/null
    FMU_DIR="$OUT/M30"
fi
SUPP_ARG=""
[ -n "${2:-}" ] && SUPP_ARG="--suppressions=$2"
LOG=${VALGRIND_LOG:-/tmp/valgrind_host.log}
PY=$(python -c "import sys; print(sys.executable)")    # the interpreter, not a pyenv shim
set +e
PYTHONMALLOC=malloc valgrind --tool=memcheck --error-limit=no --num-callers=40 ${VALGRIND_FLAGS:-} \
    --read-inline-info=yes $SUPP_ARG --log-file="$LOG" \
    "$PY" benchmarks/valgrind_host.py "$FMU_DIR/csl2024_plant.fmu" "$FMU_DIR/csl2024_controller.fmu"
rc=$?
set -e
echo "exit status: $rc"
grep "ERROR SUMMARY" "$LOG" || true
python - "$LOG" <<'PY'
import re, sys
blocks = re.split(r"\n==\d+== \n", open(sys.argv[1]).read())
def ours(b):
    return ("fmi2_cs.c" in b or "sbc_native.c" in b
            or re.search(r"\(in [^)]*/binaries/linux64/", b) is not None)
kinds = {"invalid read/write/free": r"Invalid (read|write|free)|Mismatched free",
         "uninitialised value use": r"Use of uninitialised|Conditional jump"}
for kind, pat in kinds.items():
    errs = [b for b in blocks if re.match(r"\s*==\d+== (%s)" % pat, b)]
    mine = [b for b in errs if ours(b)]
    print(f"{kind}: {len(errs)} contexts, {len(mine)} through the native binary")
    for b in mine[:3] if kind.startswith("invalid") else []:
        print(b[:3000])
PY
echo "full log: $LOG"
