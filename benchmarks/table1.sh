#!/usr/bin/env bash
# The Table 1 issue's paper-budget table (`zacl table1 --paper-budget`) in two lanes, one
# per core: `zacl table1` runs its methods one after the other under one lock, and at the
# paper's budget that is some 50 hours of one core. Each lane runs `zacl table1` on a subset
# of the methods in a directory of its own; the lane that finishes last links every
# method's run into RUNS/table1-15M and runs `zacl table1` there over all of them, which
# finds everything trained and writes the whole table (table1.md, .json, .png).
#
#   bash benchmarks/table1.sh [RUNS_DIR]     # default /work/runs; LANES=1, 2 or 3: one lane
#   bash benchmarks/table1.sh RUNS_DIR merge # the whole table from what the lanes have
#                                            # (methods not finished yet are trained here)
#   TABLE1_ARGS="--steps 2e6 --seeds 3" TABLE1_OUT=/work/runs/table1-2M \
#     bash benchmarks/table1.sh                # another budget (and another directory)
#   TABLE1_ARGS="--env predator-prey-sacl --steps 3e6 --seeds 3" \
#     TABLE1_OUT=/work/runs/table1-sacl bash benchmarks/table1.sh   # SACL's layout
#   TABLE1_LANE1=... TABLE1_LANE2=...          # other methods per lane (comma-separated)
#   TABLE1_LANE3=psro                        # a third lane (on core 0 beside lane 1, as lane
#     n runs on core (n-1) mod cores), its methods left out of the default lanes 1 and 2
#     (TABLE1_LANE2=rnad,fsp,pfsp): a method moved out of a lane goes on in that
#     lane's directory through a link (OUT-lane3/psro -> OUT-lane2/psro), so nothing is
#     trained again; the lane that finishes last merges. Used on 2026-12-24 to split lane
#     2, the longest, when the SACL table's lane gave core 0 back to the main table.
#
# Lanes (balanced by best-response steps, which are over 90% of the cost; FSP and PFSP are
# each measured as two frozen policies, PSRO-3x at 3x the budget):
#   lane 1: zacl, selfplay, psro3x      lane 2: rnad, fsp, pfsp, psro
# Logs: RUNS_DIR/table1-lane-{1,2,3}.log; where it stands: python benchmarks/table1_status.py
# (with the same TABLE1_LANE* settings).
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
LANE3=${TABLE1_LANE3:-}  # a third lane, for methods moved out of the others (see above)
without3() {  # the comma-separated methods $1 less those of lane 3
  local m out=""
  for m in ${1//,/ }; do
    [[ ",$LANE3," == *",$m,"* ]] || out="$out${out:+,}$m"
  done
  echo "$out"
}
# a default lane gives up the methods that lane 3 took; a lane set explicitly keeps its own
LANE1=${TABLE1_LANE1:-$(without3 zacl,selfplay,psro3x)}
LANE2=${TABLE1_LANE2:-$(without3 rnad,fsp,pfsp,psro)}
NLANES=2
[ -n "$LANE3" ] && NLANES=3
ALL="$LANE1,$LANE2${LANE3:+,$LANE3}"
if [[ ",$ALL," == *",,"* ]]; then
  echo "table1.sh: an empty method name in TABLE1_LANE1/2/3 ($ALL)" >&2
  exit 2
fi
dup=$(echo "$ALL" | tr ',' '\n' | sort | uniq -d | tr '\n' ' ')
if [ -n "$dup" ]; then
  echo "table1.sh: $dup in more than one lane (TABLE1_LANE1/2/3)" >&2
  exit 2
fi
mkdir -p "$RUNS"
source benchmarks/lanes.sh
restore_results "$RUNS"

# the whole table in OUT: every method's run linked from the lane that made it
merge_cmd="mkdir -p '$OUT' && for n in 1 2 3; do for d in '$OUT'-lane\$n/*/; do \
[ -d \"\$d\" ] || continue; m=\$(basename \"\$d\"); [ -e '$OUT'/\$m ] || \
ln -s \"\$(cd \"\$d\" && pwd -P)\" '$OUT'/\$m; done; done && \
'$ZACL' table1 $ARGS --methods $ALL --out '$OUT' --no-progress"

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

link_moved() {  # link_moved N METHODS: lane N's methods that another lane's directory holds
  local n=$1 methods=$2 k m
  # a method moved here from another lane goes on in that lane's directory, through a link
  mkdir -p "$OUT-lane$n"
  for m in ${methods//,/ }; do
    for k in 1 2 3; do
      if [ "$k" != "$n" ] && [ -d "$OUT-lane$k/$m" ] && [ ! -L "$OUT-lane$k/$m" ] \
          && [ ! -e "$OUT-lane$n/$m" ] && [ ! -L "$OUT-lane$n/$m" ]; then
        if pgrep -f "table1-lane-$k" > /dev/null; then
          echo "table1.sh: lane $k is running and may be training $m; stop it" \
            "(pkill -INT -f \"zacl table1\") before moving $m to lane $n" >&2
          exit 2
        fi
        ln -s "$(cd "$OUT-lane$k/$m" && pwd -P)" "$OUT-lane$n/$m"
      fi
    done
  done
}

lane() {
  local n=$1 methods=$2 k others=""
  for k in $(seq 1 "$NLANES"); do
    [ "$k" = "$n" ] || others="$others [ -e '$OUT-lane$k/done' ] &&"
  done
  local cmds="rm -f '$OUT-lane$n/done'; '$ZACL' table1 $ARGS $LANE_ARGS --methods $methods \
--out '$OUT-lane$n' --no-progress || exit \$?; touch '$OUT-lane$n/done'; \
if $others true; then $merge_cmd; fi"
  start_lane table1 "$n" "$RUNS/table1-lane-$n.log" "$cmds"
}
LANES=${LANES:-$(seq -s, 1 "$NLANES")}
METHODS_OF=("" "$LANE1" "$LANE2" "$LANE3")
for n in 1 2 3; do  # every move linked before any lane starts
  [[ "$LANES" == *$n* ]] && [ -n "${METHODS_OF[$n]}" ] && link_moved "$n" "${METHODS_OF[$n]}"
done
for n in 1 2 3; do
  case "$LANES" in
    *$n*) if [ -n "${METHODS_OF[$n]}" ]; then lane "$n" "${METHODS_OF[$n]}"
          else echo "lane $n: no methods (TABLE1_LANE$n is not set)"; fi ;;
  esac
done
