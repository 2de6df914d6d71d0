#!/usr/bin/env bash
# The Table 1 issue's paper-budget table (`zacl table1 --paper-budget`) in two lanes, one
# per core: `zacl table1` runs its methods one after the other under one lock, and at the
# paper's budget that is some 50 hours of one core. Each lane runs `zacl table1` on a subset
# of the methods in a directory of its own; the lane that finishes last links every
# method's run into RUNS/table1-15M and runs `zacl table1` there over all of them, which
# finds everything trained and writes the whole table (table1.md, .json, .png).
#
#   bash benchmarks/table1.sh [RUNS_DIR]     # default /work/runs; LANES=1 or 2: one lane
#   bash benchmarks/table1.sh RUNS_DIR merge # the whole table from what the lanes have
#                                            # (methods not finished yet are trained here)
#   TABLE1_ARGS="--steps 2e6 --seeds 3" TABLE1_OUT=/work/runs/table1-2M \
#     bash benchmarks/table1.sh                # another budget (and another directory)
#   TABLE1_ARGS="--env predator-prey-sacl --steps 3e6 --seeds 3" \
#     TABLE1_OUT=/work/runs/table1-sacl bash benchmarks/table1.sh   # SACL's layout
#   TABLE1_LANE1=... TABLE1_LANE2=...          # other methods per lane (comma-separated)
#
# Lanes (balanced by best-response steps, which are over 90% of the cost; FSP and PFSP are
# each measured as two frozen policies, PSRO-3x at 3x the budget):
#   lane 1: zacl, selfplay, psro3x      lane 2: rnad, fsp, pfsp, psro
# Logs: RUNS_DIR/table1-lane-{1,2}.log; where it stands: python benchmarks/table1_status.py.
# Resumable: pause with `pkill -INT -f "zacl table1"`
# and run the same command again. Kept across machines like the other long experiments
# (`python benchmarks/keep_results.py save`, commit results/; the lane directories keep the
# records, the merged directory only its report). Run it from a fixed checkout of the code, as
# ablations.sh says (the lanes import zacl when each lane starts):
#   git worktree add --detach /work/t1-code HEAD
#   PYTHONPATH=/work/t1-code bash benchmarks/table1.sh
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-/work/runs}
ACTION=${2:-lanes}
ZACL=${ZACL:-$PWD/.venv/bin/zacl}
ARGS=${TABLE1_ARGS:---paper-budget}
OUT=${TABLE1_OUT:-$RUNS/table1-15M}
LANE1=${TABLE1_LANE1:-zacl,selfplay,psro3x}
LANE2=${TABLE1_LANE2:-rnad,fsp,pfsp,psro}
mkdir -p "$RUNS"
source benchmarks/lanes.sh
restore_results "$RUNS"

# the whole table in OUT: every method's run linked from the lane that made it
merge_cmd="mkdir -p '$OUT' && for n in 1 2; do for d in '$OUT'-lane\$n/*/; do \
[ -d \"\$d\" ] || continue; m=\$(basename \"\$d\"); [ -e '$OUT'/\$m ] || \
ln -s \"\$(cd \"\$d\" && pwd)\" '$OUT'/\$m; done; done && \
'$ZACL' table1 $ARGS --methods $LANE1,$LANE2 --out '$OUT' --no-progress"

if [ "$ACTION" = merge ]; then
  bash -c "$merge_cmd"
  exit $?
fi

# a lane holds only some of the methods: the cross-play over every response (zacl table1
# once all its methods are done) belongs to the merged table, not to a lane's (a checkout
# from before cross-play has no such option, and does none)
LANE_ARGS=""
if "$ZACL" table1 --help 2>/dev/null | grep -q -- --no-cross-play; then
  LANE_ARGS="--no-cross-play"
fi

lane() {
  local n=$1 methods=$2 other=$(( 3 - $1 ))
  local cmds="rm -f '$OUT-lane$n/done'; '$ZACL' table1 $ARGS $LANE_ARGS --methods $methods \
--out '$OUT-lane$n' --no-progress || exit \$?; touch '$OUT-lane$n/done'; \
if [ -e '$OUT-lane$other/done' ]; then $merge_cmd; fi"
  start_lane table1 "$n" "$RUNS/table1-lane-$n.log" "$cmds"
}
case "${LANES:-1,2}" in
  *1*) lane 1 "$LANE1" ;;
esac
case "${LANES:-1,2}" in
  *2*) lane 2 "$LANE2" ;;
esac
