#!/usr/bin/env bash
# The README's main job timed on a fresh clone in a fresh venv with an empty kernel cache:
#   bash benchmarks/fresh_clone.sh [REPO]        (REPO: this checkout by default)
# prints the wall time of each step and the CPU time (user + system) of the whole job.
set -euo pipefail
REPO=${1:-$(cd "$(dirname "$0")/.." && pwd)}
DIR=$(mktemp -d)
unset PYTHONPATH
export SBCONTROL_CACHE=$DIR/cache
git clone -q "$REPO" "$DIR/sbcontrol"
cd "$DIR/sbcontrol"
python3 -m venv .venv
. .venv/bin/activate
step() { local t0; t0=$(date +%s.%N); "$@" > "$DIR/$1.log" 2>&1; echo "$(echo "$(date +%s.%N) - $t0" | bc)"; }
T_PIP=$(step python -m pip install -q -e .)
T_BUILD=$(step python build_fmu.py)
T_RUN=$(step sbcontrol run csl2024 --fmu --out results/csl2024_fmu)
tail -1 "$DIR/sbcontrol.log" 2>/dev/null || true
times > "$DIR/times"
echo "pip install ${T_PIP%.*} s, build_fmu.py ${T_BUILD%.*} s, sbcontrol run --fmu ${T_RUN%.*} s wall"
echo "CPU of the job (children: user system): $(tail -1 "$DIR/times")"
