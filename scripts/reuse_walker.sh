#!/usr/bin/env bash
# Neural off-policy SAIL on the walker (issue 14, part 1): the sample-efficiency study, across sessions.
#
#   scripts/reuse_walker.sh run  [RUNS]   train each RATIO:SEED[:FRAMES[:GAMMA[:RADIUS[:HOLDOUT]]]] in turn (default
#                                         "4:1 8:1 2:1 4:0 4:2 8:0 8:2 2:0 2:2"), resuming from its kept checkpoint if
#                                         there is one; FRAMES is algo.replay_frames (default 100000), GAMMA algo.gamma
#                                         (default 1), RADIUS algo.trust_radius (default none), HOLDOUT a tuned BC start
#                                         (domain.bc_holdout=HOLDOUT with domain.bc_patience=300; default the paper's BC);
#                                         run folder rRATIO[_fFRAMES][_gGAMMA][_tRADIUS][_hHOLDOUT]_seedS (e.g. 4:2:25000,
#                                         4:2::0.99, 4:2:::0.25, 4:2:::0.25:0.1)
#   scripts/reuse_walker.sh keep [RUNS]   copy each run's files (the policies, results, logs; for an unfinished run
#                                         also checkpoint.pt, 16.0 MB with its replay buffer) into
#                                         checkpoints/reuse_walker/
#   scripts/reuse_walker.sh eval [RUNS]   each finished run's BC and SAIL policies on 1000 noisy traversals at
#                                         evaluation seed S + 10000 (the on-policy seeds' traversals; EVAL_SETS=
#                                         "own common" or "common" adds or takes the common set 20000) into
#                                         runs/reuse_walker/eval_rRATIO_seedS_evalE/ (keep copies it); EVAL_BC=reuse:
#                                         only SAIL's, where another run of the seed tested an identical BC there
#                                         (tested_bc in _kept_runs.sh)
#   scripts/reuse_walker.sh best [RUNS]   each finished run's best snapshot by its training-time evaluations
#                                         (python -m torchrl_sail.best_snapshot) on the same 1000 traversals, into
#                                         runs/reuse_walker/best_rRATIO_seedS_evalE/ (keep copies it); when the rule
#                                         picks the final iterate, the final policy's test is copied, not re-run
#   scripts/reuse_walker.sh table         python -m torchrl_sail.aggregate --compare --metric failure_rate
#                                         --lower-better over the finished runs (here, else their kept copies) and
#                                         every on-policy seed with a kept curve (runs/walker5 or checkpoints/walker5:
#                                         seeds 0, 2, 3, 4), in runs/reuse_walker_table/, and docs/reuse_walker.png
#                                         with failure and success rate against frames (log axis); the runs from
#                                         a tuned BC (HOLDOUT) belong to scripts/compare_walker.sh's table
#
# Every run does the same TD work: 14800 iterations of 1536 TD transitions (about 70 min on a quiet
# 2-core machine); the replay ratio sets the new frames per iteration, so the runs end at different
# frame counts: ratio 2 -> 16 walkers x 48 = 768 frames per iteration (11.4M in all), 4 -> 8 x 48 (5.68M),
# 8 -> 4 x 48 (2.84M). runs/ is ignored by git; checkpoints/reuse_walker/ is committed.
set -euo pipefail
cd "$(dirname "$0")/.."
cmd=${1:-run}
runs=${2:-4:1 8:1 2:1 4:0 4:2 8:0 8:2 2:0 2:2}
common="domain=walker algo=sail_reuse domain.train_eval_episodes=100 eval.episodes=100"

envs_for() { case $1 in 2) echo 16 ;; 4) echo 8 ;; 8) echo 4 ;; *) echo "ratio $1: not one of 2, 4, 8" >&2; exit 2 ;; esac; }
# iterations between the 100-traversal training evaluations (about 49 s each here): every 192k frames at
# ratios 4 and 8 (the same frame grid), every 384k at ratio 2
eval_every() { case $1 in 8) echo 1000 ;; *) echo 500 ;; esac; }

if [ "$cmd" = table ]; then
  table=runs/reuse_walker_table  # each finished run's results.json, from runs/ or else its kept copy
  rm -rf "$table"
  for src in runs/reuse_walker/r*_seed* checkpoints/reuse_walker/r*_seed*; do
    [ -f "$src/results.json" ] && [ ! -d "$table/${src##*/}" ] || continue
    case ${src##*/} in *_h*) continue ;; esac  # the tuned-BC starts: issue 13's comparison (compare_walker.sh table)
    mkdir -p "$table/${src##*/}" && cp "$src/results.json" "$table/${src##*/}/"
  done
  for s in 0 1 2 3 4; do  # every kept on-policy seed (0, 2, 3, 4: seed 1's curve was not kept as data)
    for src in runs/walker5/seed$s checkpoints/walker5/seed$s; do
      if [ -f "$src/results.json" ]; then
        mkdir -p "$table/onpolicy_seed$s" && cp "$src/results.json" "$table/onpolicy_seed$s/" && break
      fi
    done
  done
  python -m torchrl_sail.aggregate "$table" --compare --metric failure_rate --lower-better \
    --figure docs/reuse_walker.png --also-plot success_rate --ylim 0 0.5 --logx --reference "on-policy SAIL seed 1, 22.8M frames (1000 traversals, this machine)=0.103"
  exit 0
fi

. scripts/_kept_runs.sh

for rs in $runs; do
  IFS=: read -r ratio seed frames gamma radius holdout <<< "$rs"
  tag=r$ratio${frames:+_f$frames}${gamma:+_g$gamma}${radius:+_t$radius}${holdout:+_h$holdout}
  extra="${frames:+algo.replay_frames=$frames} ${gamma:+algo.gamma=$gamma} ${radius:+algo.trust_radius=$radius}"
  extra+=" ${holdout:+domain.bc_holdout=$holdout domain.bc_patience=300}"
  run=runs/reuse_walker/${tag}_seed$seed
  kept=checkpoints/reuse_walker/${tag}_seed$seed
  case $cmd in
    run)
      resume=$(restore_run "$run" "$kept")
      if [ -f "$run/results.json" ]; then echo "$tag seed $seed: finished ($run/results.json)"; continue; fi
      echo "$tag seed $seed: $( [ $resume = true ] && echo resuming || echo starting ) in $run"
      sail $common seed="$seed" algo.replay_ratio="$ratio" domain.num_envs="$(envs_for "$ratio")" \
        trainer.eval_interval="$(eval_every "$ratio")" $extra hydra.run.dir="$run" resume=$resume
      ;;
    eval)
      sets=$(eval_seeds "$seed" own)
      restore_run "$run" "$kept" >/dev/null  # a kept finished run (a fresh checkout) is tested from its copy
      [ -f "$run/results.json" ] || { echo "$tag seed $seed: not finished ($run)"; continue; }
      for ev in $sets; do
        out=runs/reuse_walker/eval_${tag}_seed${seed}_eval$ev
        if done=$(tested "$out"); then echo "$tag seed $seed: evaluated ($done)"; continue; fi
        if [ "${EVAL_BC:-test}" = reuse ]; then  # another run's test of an identical BC file stands for this one's
          tested_bc "$run/bc_policy.pt" "$seed" "$ev" || exit 1
          walker_eval "$out" "$seed" "$ev" "[sail]" domain.checkpoints.sail="$PWD/$run/sail_policy.pt"
        else
          eval_run "$run" "$out" "$seed" "$ev"
        fi
      done
      ;;
    best)
      restore_run "$run" "$kept" >/dev/null
      [ -f "$run/results.json" ] || { echo "$tag seed $seed: not finished ($run)"; continue; }
      ev=$((seed + 10000)); out=runs/reuse_walker/best_${tag}_seed${seed}_eval$ev
      if done=$(tested "$out"); then echo "$tag seed $seed: evaluated ($done)"; continue; fi
      eval_best "$run" "$out" "$seed" "$ev" "$(tested runs/reuse_walker/eval_${tag}_seed${seed}_eval$ev || true)"
      ;;
    keep)
      [ -d "$run" ] || { echo "$tag seed $seed: no run in $run"; continue; }
      keep_evals checkpoints/reuse_walker runs/reuse_walker/eval_${tag}_seed${seed}_eval* \
        runs/reuse_walker/best_${tag}_seed${seed}_eval*
      files="checkpoint.pt bc_policy.pt sail_policy.pt results.json app.log fig3.png"
      if [ -f "$run/results.json" ]; then  # finished: the 16 MB checkpoint (its replay buffer) is not kept
        files="bc_policy.pt sail_policy.pt sail_best_policy.pt best_snapshot.json results.json app.log fig3.png"
        rm -f "$kept/checkpoint.pt"
      fi
      # shellcheck disable=SC2086
      keep_run "$run" "$kept" $files
      echo "$tag seed $seed: kept in $kept ($(du -sh "$kept" | cut -f1))"
      ;;
    *) echo "usage: $0 run|eval|best|keep|table [RATIO:SEED[:FRAMES[:GAMMA[:RADIUS[:HOLDOUT]]]] ...]" >&2; exit 2 ;;
  esac
done
