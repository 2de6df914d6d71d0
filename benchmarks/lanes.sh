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
  ZACL_DEVICES=${ZACL_DEVICES:-1} nohup bash -c "$cmds" "$name-lane-$n" >> "$log" 2>&1 &
  echo "lane $n: started (log $log)"
}

#   restore_results RUNS          # put back the results kept in the repository (results/)
#                                 # that RUNS lacks, e.g. on a new machine (keep_results.py)
restore_results() {
  "${PYTHON:-$PWD/.venv/bin/python}" benchmarks/keep_results.py restore --runs "$1"
}
