#!/usr/bin/env bash
# The curriculum issue's claim test: ZACL against self-play (MAPPO) at equal samples on
# predator-prey and predator-prey-sacl, 3 seeds x 5M steps each, exploitability of the prey
# at 3 points along training by 3 best responses per snapshot at 2x its budget.
#
#   bash benchmarks/curriculum_claim.sh [RUNS_DIR]     # default /work/runs
#
# Runs the two comparisons side by side (one per core), in the background, logging to
# RUNS_DIR/claim-*.log. Resumable: run it again after an interruption and every finished
# piece is kept, every interrupted one continues from its checkpoint. Reports:
# RUNS_DIR/claim-pp/compare.md and RUNS_DIR/claim-sacl/compare.md (rewritten after every
# round of best responses, so partial results can be read at any time).
# Cost on the 2-core VM: training ~25 min per env, best responses ~3 h per env (360M steps).
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-/work/runs}
ZACL=${ZACL:-.venv/bin/zacl}
mkdir -p "$RUNS"
for pair in "predator-prey claim-pp" "predator-prey-sacl claim-sacl"; do
  set -- $pair
  if pgrep -f "compare $1 .*--out $RUNS/$2" > /dev/null; then
    echo "$2: already running"
    continue
  fi
  nohup "$ZACL" compare "$1" --methods mappo,zacl --steps 5e6 --seeds 3 --points 3 \
    --br-seeds 3 --br-mult 2 --out "$RUNS/$2" --no-progress >> "$RUNS/$2.log" 2>&1 &
  echo "$2: started (log $RUNS/$2.log)"
done
