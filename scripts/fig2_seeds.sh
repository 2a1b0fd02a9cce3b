#!/usr/bin/env bash
# Fig. 2 over five seeds (issue 14): every method at every sample size, one run per seed, resumable
# across sessions (a finished run is marked by its results.json and skipped).
#
#   scripts/fig2_seeds.sh run [METHODS] [SEEDS] [SIZES]   default: all four methods, seeds 0-4, 10..3000
#   scripts/fig2_seeds.sh table                            the table (runs/fig2/fig2.md) and docs/fig2_racetrack.png
#                                                          (y axis clipped to [-1, 5]: a collapsed seed's band spans tens)
#
# Methods: shrink (sail_uniform, split_half=shrink: the default), paper (sail_uniform, split_half=off: the
# paper's setting), average (split_half=average: the two halves without the shrinkage, an ablation; not in
# the default list), reuse (sail_reuse), reuse_eps (sail_reuse collecting with algo.behavior_epsilon=0.1; not in
# the default list), relent (relent_irl: 4 trials per seed, trial 0 on the seed's
# sail_uniform episodes). Two runs go at a time (JOBS=1 for one); several instances may run at once (a run in
# progress is marked by <run>.running). runs/ is ignored by git.
set -euo pipefail
cd "$(dirname "$0")/.."
cmd=${1:-run}
methods=${2:-shrink paper relent reuse}
seeds=${3:-0 1 2 3 4}
sizes=${4:-10 30 100 300 1000 3000}
jobs=${JOBS:-2}
root=runs/fig2
export OMP_NUM_THREADS=1

one() {  # method size seed
  local m=$1 n=$2 s=$3 dir=$root/$1/n$2_s$3 args
  [ -f "$dir/results.json" ] && return 0
  # another instance of this script is running it (two instances may share the work)
  if [ -f "$dir.running" ] && kill -0 "$(cat "$dir.running")" 2>/dev/null; then return 0; fi
  case $m in
    shrink) args="algo=sail_uniform algo.split_half=shrink" ;;
    paper)  args="algo=sail_uniform algo.split_half=off" ;;
    average) args="algo=sail_uniform algo.split_half=average" ;;
    reuse)  args="algo=sail_reuse" ;;
    reuse_eps) args="algo=sail_reuse algo.behavior_epsilon=0.1" ;;
    relent) args="algo=relent_irl algo.trials=4" ;;
    *) echo "unknown method $m" >&2; return 2 ;;
  esac
  mkdir -p "$dir"
  echo "$BASHPID" > "$dir.running"
  sail domain=racetrack $args algo.sample_episodes="$n" seed="$s" eval.episodes=200 trainer.progress=false \
    hydra.run.dir="$dir" > "$dir.log" 2>&1 || echo "failed: $dir (see $dir.log)"
  rm -f "$dir.running"
}

case $cmd in
  run)
    for m in $methods; do for n in $sizes; do for s in $seeds; do
      while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do sleep 2; done
      one "$m" "$n" "$s" &
    done; done; done
    wait
    ;;
  table)
    python -m torchrl_sail.aggregate "$root" --fig2 docs/fig2_racetrack.png --ylim -1 5
    ;;
  *) echo "usage: $0 run|table [METHODS] [SEEDS] [SIZES]" >&2; exit 2 ;;
esac
