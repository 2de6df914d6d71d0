#!/usr/bin/env bash
# The ablations issue's results: the paper's four ablation families (Figs. 6, 7, 8, 10) on
# predator-prey, 3 seeds x 2M steps per variant, the prey's exploitability at 3 points along
# training by 3 best responses per snapshot at 2x its budget (`zacl ablate`).
#
#   bash benchmarks/ablations.sh [RUNS_DIR]     # default /work/runs
#   LANES=1 bash benchmarks/ablations.sh        # only lane 1 (likewise LANES=2)
#
# Two lanes run side by side (one per core), in the background, each family after the
# other: sampler then rescore, and metric then p_exp. Logs: RUNS_DIR/abl-lane-{1,2}.log.
# Resumable: run it again after an interruption (e.g. `pkill -INT -f "zacl ablate"`, which
# checkpoints the current piece) and every finished piece is kept, every interrupted one
# continues from its checkpoint. Reports: RUNS_DIR/abl-FAMILY/ablate.md (rewritten after
# every round of best responses, so partial results can be read at any time).
# The lanes import zacl when each family starts, so run them from a fixed checkout of the
# code the ablations began with, not from a working tree that changes meanwhile:
#   git worktree add --detach /work/abl-code 0f74fe1   # minibatch shuffle = sort
#   PYTHONPATH=/work/abl-code bash benchmarks/ablations.sh
# (the default shuffle became feistel after that commit; every variant and best response of
# these families was made with sort). The reports the lanes write come from that checkout's
# code too, whose verdicts still use the older rule (the difference's interval holding 0);
# `python benchmarks/keep_results.py save` writes them again with the current code (tied
# while the two variants' intervals overlap, with Welch's p) before it keeps them.
# A new machine loses RUNS_DIR: `python benchmarks/keep_results.py save` keeps the finished
# best responses' records in results/ (commit it), and this script puts them back first.
# Cost on the 2-core VM: per variant ~6M training steps and 72M-144M best-response steps
# (2x, trained on to 4x while still improving), so 1-2 h per variant with both lanes
# running: 10 distinct variants, 5-10 h in all.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-/work/runs}
ZACL=${ZACL:-$PWD/.venv/bin/zacl}
ENV=${ENV_NAME:-predator-prey}
mkdir -p "$RUNS"
source benchmarks/lanes.sh
# Every family holds the default ZACL as one variant (metric's variance, sampler's buffer,
# rescore's latest, p_exp's p0_7): the same config, seeds and best responses, so it is
# trained once, in abl-metric/variance, and the others link to it. Two lanes reaching it at
# once never train it twice (compare.in_turn puts it off and waits for the other).
share_default() {
  local link="$RUNS/abl-$1/$2"
  mkdir -p "$RUNS/abl-$1" "$RUNS/abl-metric/variance"
  [ -L "$link" ] && return
  [ -e "$link" ] && mv "$link" "$RUNS/abl-$1/unshared-$2"  # kept, not lost
  ln -s ../abl-metric/variance "$link"
}
share_default sampler buffer
share_default rescore latest
share_default p_exp p0_7
restore_results "$RUNS"
lane() {
  local n=$1; shift
  local cmds=""
  for fam in "$@"; do
    cmds+="\"$ZACL\" ablate $fam $ENV --seeds 3 --steps 2e6 --points 3 --br-seeds 3 "
    cmds+="--br-mult 2 --out \"$RUNS/abl-$fam\" --no-progress || exit \$?; "
  done
  start_lane ablations "$n" "$RUNS/abl-lane-$n.log" "$cmds"
}
case ${LANES:-1,2} in *1*) lane 1 sampler rescore ;; esac
case ${LANES:-1,2} in *2*) lane 2 metric p_exp ;; esac
