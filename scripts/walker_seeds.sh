#!/usr/bin/env bash
# The walker's training seeds at the paper's settings (issue 12, part 4), across working sessions.
#
#   scripts/walker_seeds.sh run  [SEEDS]   train each seed in turn (default "0 2 3 4"; seed 1 is the
#                                          shipped run), resuming from its kept checkpoint if there is one
#   scripts/walker_seeds.sh keep [SEEDS]   copy each run's small files (checkpoint.pt about 2 MB, the BC
#                                          and SAIL policies, the config, the logs, the 1000-traversal evaluations'
#                                          results.json) into checkpoints/walker5/
#                                          so a later session, on a fresh checkout, resumes from them
#   scripts/walker_seeds.sh eval [SEEDS]   1000 noisy traversals of each finished seed's BC and SAIL
#                                          policies (seed 1: the shipped ones), at evaluation seeds S + 10000
#                                          and 20000, each skipped once its results.json exists; then
#                                          python -m torchrl_sail.aggregate runs/walker5 --walker
#                                          prints the table per seed and the mean +- 95% CI over seeds
#   scripts/walker_seeds.sh best [SEEDS]   the same for each finished seed's best snapshot by its training-time
#                                          evaluations (python -m torchrl_sail.best_snapshot), into
#                                          runs/walker5/best_seedS_evalE/
#
# One seed is about 22.8M frames: 3-5 h on a 2-core machine (Box2D bounds it). runs/ is ignored by git;
# checkpoints/walker5/ is committed. A finished run is marked by its results.json.
set -euo pipefail
cd "$(dirname "$0")/.."
cmd=${1:-run}
seeds=${2:-0 2 3 4}
train_args="domain=walker algo=sail eval.episodes=50 domain.train_eval_episodes=50 trainer.eval_interval=500 trainer.checkpoint_interval=250"

. scripts/_kept_runs.sh

for s in $seeds; do
  run=runs/walker5/seed$s
  kept=checkpoints/walker5/seed$s
  resume=false
  [ "$cmd" != keep ] && resume=$(restore_run "$run" "$kept")  # also a seed finished in an earlier session
  case $cmd in
    run)
      if [ -f "$run/results.json" ]; then echo "seed $s: finished ($run/results.json)"; continue; fi
      echo "seed $s: $( [ $resume = true ] && echo resuming || echo starting ) in $run"
      sail $train_args seed="$s" hydra.run.dir="$run" resume=$resume
      ;;
    keep)
      [ -d "$run" ] || { echo "seed $s: no run in $run"; continue; }
      keep_run "$run" "$kept" checkpoint.pt bc_policy.pt sail_policy.pt sail_best_policy.pt best_snapshot.json \
        results.json app.log
      keep_evals checkpoints/walker5 runs/walker5/eval_seed${s}_eval* runs/walker5/best_seed${s}_eval*  # the 1000-traversal tables
      echo "seed $s: kept in $kept ($(du -sh "$kept" | cut -f1))"
      ;;
    eval)
      src=$run
      if [ "$s" = 1 ] && [ ! -f "$run/results.json" ]; then
        src=torchrl_sail/assets/walker  # seed 1 is the shipped run: its BC and SAIL policies
      elif [ ! -f "$run/results.json" ]; then
        echo "seed $s: not finished"; continue
      fi
      for eseed in $((s + 10000)) 20000; do
        out=runs/walker5/eval_seed${s}_eval${eseed}
        if [ -f "$out/results.json" ]; then echo "seed $s: evaluated at $eseed ($out)"; continue; fi
        eval_run "$src" "$out" "$s" "$eseed"
      done
      ;;
    best)
      [ -f "$run/results.json" ] || { echo "seed $s: not finished"; continue; }
      for eseed in $((s + 10000)) 20000; do
        out=runs/walker5/best_seed${s}_eval${eseed}
        if [ -f "$out/results.json" ]; then echo "seed $s: best snapshot evaluated at $eseed ($out)"; continue; fi
        eval_best "$run" "$out" "$s" "$eseed" "$(tested runs/walker5/eval_seed${s}_eval${eseed} || true)"
      done
      ;;
    *) echo "usage: $0 run|keep|eval|best [SEEDS]" >&2; exit 2 ;;
  esac
done
