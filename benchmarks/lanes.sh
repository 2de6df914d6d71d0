# Sourced by the long experiment scripts (ablations.sh, sweeps.sh): background "lanes", one
# per core, each running its commands one after the other.
#
#   start_lane NAME N LOG CMDS   # run the shell string CMDS in the background as lane N of
#                                # NAME, appending to LOG; a no-op while that lane runs
start_lane() {
  local name=$1 n=$2 log=$3 cmds=$4
  if pgrep -f "$name-lane-$n" > /dev/null; then
    echo "lane $n: already running"
    return
  fi
  # the lane's name is in its command line, so a second call finds it running
  # one device per lane (ZACL_DEVICES=1): the lanes already share the cores between them
  local pin=() cores
  cores=$(nproc 2>/dev/null || echo 1)
  # Each lane on a core of its own (lane n on core n-1), with XLA:CPU's Eigen single-threaded:
  # two best-response processes at once made 1.08-1.20x more env steps in all pinned than
  # not, 1.11-1.29x pinned and single-threaded (2 rounds, 2-core VM, 2026-12-17). Pinned,
  # XLA sees one core and splits its kernels otherwise, so a run is not bit-identical to
  # an unpinned one (as on a machine with another core count); it is the same
  # from run to run. ZACL_PIN_LANES=0 turns it off.
  local flags=${XLA_FLAGS:-}
  if [ "${ZACL_PIN_LANES:-1}" != 0 ] && [ "$cores" -ge 2 ] && command -v taskset > /dev/null; then
    pin=(taskset -c $(( (n - 1) % cores )))
    flags="${flags:+$flags }--xla_cpu_multi_thread_eigen=false"
  fi
  ZACL_DEVICES=${ZACL_DEVICES:-1} XLA_FLAGS=$flags \
    nohup "${pin[@]}" bash -c "$cmds" "$name-lane-$n" >> "$log" 2>&1 &
  echo "lane $n: started${pin:+ on core $(( (n - 1) % cores ))} (log $log)"
}

#   restore_results RUNS          # put back the results kept in the repository (results/)
#                                 # that RUNS lacks, e.g. on a new machine (keep_results.py)
restore_results() {
  "${PYTHON:-$PWD/.venv/bin/python}" benchmarks/keep_results.py restore --runs "$1"
}
