#!/usr/bin/env bash
# The Table 1 issue's tuning sweeps: for every method the one or two knobs the paper leaves
# open, a few settings each, at a reduced budget (3 seeds x 1.008M steps: a whole number of
# iterations at 100 and at 200 envs, so every setting has the same budget), measured by the same
# best-response protocol as Table 1 (3 best responses per run at 2x its budget, the
# strongest per seed; the frozen team is what the method outputs: FSP's and PSRO's mixture,
# the latest policy otherwise). Each family is one `zacl compare` whose first method is the
# current default. ZACL's knobs get the same number of settings as R-NaD's.
#
#   bash benchmarks/sweeps.sh [RUNS_DIR]      # default /work/runs; LANES=1 or 2: one lane
#   python benchmarks/sweep_report.py [RUNS_DIR]   # the table for docs/zerosum.md
#
# Two lanes run side by side (one per core) in the background: zacl, fsp, psro; and rnad,
# pfsp. Logs: RUNS_DIR/sweep-lane-{1,2}.log; reports RUNS_DIR/sweep-FAMILY/compare.md.
# Resumable like ablations.sh (pause: pkill -INT -f "zacl compare"; run it again), and kept
# across machines the same way (`python benchmarks/keep_results.py save`, then commit results/).
# Cost on the 2-core VM: ~20 min per setting with both lanes busy, 19 settings, ~3.5 h.
#
# Why these settings (predator-prey: 100 envs x 80 steps = 8000 steps per iteration, so
# 1M steps = 125 iterations and the paper's 15M = 1875):
# - R-NaD: eta 0.2 was sized for payoffs of +-1; the game pays 10 per catch, so eta 2 is
#   the same strength relative to the reward and eta 10 a stronger one. The regularisation
#   policy is replaced every 50 iterations (2 times in 1M steps, 37 in 15M); every 10 is 12
#   times in 1M.
# - FSP/PFSP: a ring of 20 snapshots every 10 iterations spans all of a 1M run but only the
#   last 11% of a 15M one; snapshot_every=1 spans the last 16% of a 1M run, so "recent"
#   against "default" here is "the last ~15%" against "the whole history" at 15M. A team's
#   latest policy learns from its half of the envs; num_envs=200 gives each team's latest
#   policy as many envs per iteration as self-play's (the same as playing all 100 envs once
#   per team), at half the iterations for the same samples.
# - PSRO: the budget is split into psro_population generations, so the population sets the
#   best-response length (1M / N steps each); payoff estimation costs N^2 x 100 episodes
#   (7% of 1M at N = 3, 20% at N = 5; 1.3% and 3.6% of 15M).
# - ZACL: P_exp (the share of episodes started from the buffer) and delta (the distance
#   below which a candidate is a duplicate).
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-/work/runs}
ZACL=${ZACL:-$PWD/.venv/bin/zacl}
mkdir -p "$RUNS"
source benchmarks/lanes.sh
restore_results "$RUNS"
declare -A METHODS=(
  [zacl]="default=zacl p0_5=zacl,p_exp=0.5 p0_9=zacl,p_exp=0.9 delta0_5=zacl,delta=0.5 delta2=zacl,delta=2"
  [rnad]="default=rnad eta2=rnad,rnad_eta=2 eta10=rnad,rnad_eta=10 reg10=rnad,rnad_reg_every=10 eta2_reg10=rnad,rnad_eta=2,rnad_reg_every=10"
  [fsp]="default=fsp recent=fsp,snapshot_every=1 envs200=fsp,num_envs=200"
  [pfsp]="default=pfsp recent=pfsp,snapshot_every=1 envs200=pfsp,num_envs=200"
  [psro]="default=psro n2=psro,psro_population=2 n5=psro,psro_population=5"
)
lane() {
  local n=$1; shift
  local cmds=""
  for fam in "$@"; do
    cmds+="\"$ZACL\" compare predator-prey"
    for m in ${METHODS[$fam]}; do cmds+=" --methods $m"; done
    cmds+=" --steps 1008000 --seeds 3 --points 1 --br-seeds 3 --br-mult 2"
    cmds+=" --out \"$RUNS/sweep-$fam\" --no-progress || exit \$?; "
  done
  start_lane sweeps "$n" "$RUNS/sweep-lane-$n.log" "$cmds"
}
case ${LANES:-1,2} in *1*) lane 1 zacl fsp psro ;; esac
case ${LANES:-1,2} in *2*) lane 2 rnad pfsp ;; esac
