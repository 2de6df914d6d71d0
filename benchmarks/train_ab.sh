#!/usr/bin/env bash
# A real `zacl train` in two checkouts, taking turns (A B B A), each in a fresh process with
# its own checkout's defaults (so an old checkout that could not split a seed over the cores
# runs on one device, and a new one as its default does): wall time and the run's own env
# steps/s after compilation. Run it on a quiet machine. Not part of CI.
#
#   git worktree add --detach /tmp/zacl-old COMMIT
#   bash benchmarks/train_ab.sh /tmp/zacl-old . hide-and-seek --steps 2e6 \
#       --set network=mlp --set hidden=64,64
#
# Both use this checkout's venv (PYTHON, default .venv/bin/python) with PYTHONPATH at each
# checkout, and `python -m zacl.cli train ... --no-progress --no-eval` (old checkouts have no
# console entry point of the same name).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-$PWD/.venv/bin/python}
A=$(cd "$1" && pwd); B=$(cd "$2" && pwd); shift 2
one() {  # CHECKOUT LABEL TRAIN_ARGS...
  local w=$1 label=$2 d t0 t1 rc
  shift 2
  d=$(mktemp -d)
  t0=$(date +%s.%N)
  (cd "$w" && PYTHONPATH=$w "$PY" -m zacl.cli train "$@" --out "$d/run" --no-progress \
     --no-eval > "$d/log" 2>&1)
  rc=$?
  t1=$(date +%s.%N)
  echo "$label: rc $rc, wall $(awk "BEGIN {printf \"%.1f\", $t1 - $t0}") s; $(grep -h 'env steps/s' "$d/log" | tail -n 1)"
  rm -rf "$d"
}
for w in A B B A; do
  if [ $w = A ]; then one "$A" "A ($A)" "$@"; else one "$B" "B ($B)" "$@"; fi
done
