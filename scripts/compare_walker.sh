#!/usr/bin/env bash
# The walker comparison (issue 13): GAIL and SQIL + BC from each seed's BC start, across sessions.
#
#   scripts/compare_walker.sh run  [RUNS]   train each METHOD:SEED in turn (default "gail:1 gail:0 gail:2"),
#                                           resuming from its kept checkpoint if there is one
#   scripts/compare_walker.sh eval [RUNS]   each finished run's BC and final policy on 1000 noisy traversals at
#                                           evaluation seeds S + 10000 and 20000 (issue 12's test sets) into
#                                           runs/compare_walker/eval_METHOD_seedS_evalE/ (EVAL_SETS="own" or
#                                           "common": only one of the two; EVAL_BC=reuse: the BC is not tested
#                                           again where another run of the seed (GAIL's, on-policy SAIL's in
#                                           walker5, a replay run's) tested an identical BC file on that set)
#   scripts/compare_walker.sh keep [RUNS]   copy each run's small files (checkpoint.pt, the policies, results,
#                                           logs) and its evaluations into checkpoints/compare_walker/ (not
#                                           SQIL's checkpoint.pt: its replay buffer makes it about 65 MB)
#   scripts/compare_walker.sh table         python -m torchrl_sail.aggregate --compare over these runs, the
#                                           on-policy SAIL seeds (runs/walker5) and the bounded replay runs
#                                           (runs/reuse_walker r4_t0.25, and r4_t0.25_h0.1 from the tuned BC), the
#                                           tuned BC (bc_tuned), or their kept copies, in
#                                           runs/compare_walker_table/: curves from the training evaluations,
#                                           each run's final point its 1000-traversal test at S + 10000 where
#                                           one exists (scripts/with_test_eval.py); failure and success rate
#                                           against frames in docs/compare_walker.png; TABLE_SET=common: the
#                                           same over the runs tested on the common set 20000, with those tests
#                                           as the final points, in runs/compare_walker_table_common/, no figure
#
# METHOD is one of
#   gail     GAIL, logit reward, from BC: lr 5e-5, 4 PPO epochs, 20 critic-only rounds, 1400 rounds of 4096
#            frames (5.73M frames, the bounded replay runs' budget); the settings of the one walker trial that
#            beat its BC start (README); seed 1 continues that trial (checkpoints/gail_walker/, 800 rounds)
#   gail_scratch  GAIL, logit reward, from the untrained actor (algo.start=scratch), the walker domain's GAIL
#            defaults (lr 3e-4, 10 PPO epochs, no critic-only rounds: nothing to protect), the same 1400 rounds
#            (5.73M frames): one run, to show what the BC start does
#   bc_tuned BC with a held-out slice (domain.bc_holdout=0.1, its best epoch kept, domain.bc_patience=300): the
#            tuned BC of the walker section, no environment frames; its test is BC's own (eval tests [bc])
#   sqil_bc  SQIL + BC (bc_weight 100, actor lr 3e-4, 2560 critic-only SAC steps), 16 SAC steps per 256 frames,
#            4000 rounds (1.02M frames): the variant that held its BC start where SQIL alone collapsed
#
# One GAIL seed is about 2-3 h on a quiet 2-core machine (Box2D and PPO); runs/ is ignored by git,
# checkpoints/compare_walker/ is committed. A finished run is marked by its results.json.
set -euo pipefail
cd "$(dirname "$0")/.."
cmd=${1:-run}
runs=${2:-gail:1 gail:0 gail:2}
common="domain=walker domain.collector=local domain.train_eval_episodes=32 eval.episodes=64"

args_for() {
  case $1 in
    gail) echo "algo=gail algo.critic_warmup_rounds=20 algo.policy_lr=5e-5 algo.ppo_epochs=4 trainer.iterations=1400 trainer.eval_interval=50" ;;
    bc_tuned) echo "algo=bc domain.bc_holdout=0.1 domain.bc_patience=300 eval.episodes=64" ;;
    gail_scratch) echo "algo=gail algo.start=scratch trainer.iterations=1400 trainer.eval_interval=50" ;;
    sqil_bc) echo "algo=sqil algo.bc_weight=100 algo.actor_lr=3e-4 algo.critic_warmup_steps=2560 algo.updates_per_round=16 trainer.iterations=4000 trainer.eval_interval=250 trainer.checkpoint_interval=250" ;;
    *) echo "method $1: not one of bc_tuned, gail, gail_scratch, sqil_bc" >&2; exit 2 ;;
  esac
}
algo_of() { case $1 in sqil_bc) echo sqil ;; gail_scratch) echo gail ;; bc_tuned) echo bc ;; *) echo "$1" ;; esac; }
# common_for METHOD: the options every run of METHOD shares (BC alone has no collector or training evaluations)
common_for() { case $1 in bc_tuned) echo "domain=walker" ;; *) echo "$common" ;; esac; }
# finished RUN METHOD: RUN's results.json shows the method's whole budget (a kept run may have stopped at a
# smaller one, e.g. the 800-round GAIL trial: it resumes)
finished() {
  local want
  want=$(args_for "$2" | tr ' ' '\n' | sed -n 's/^trainer.iterations=//p')
  want=${want:-0}  # bc_tuned: no iterations
  [ -f "$1/results.json" ] && [ "$(python -c 'import json, sys; print(json.load(open(sys.argv[1] + "/results.json"))["timings"]["iterations"])' "$1")" -ge "$want" ]
}

. scripts/_kept_runs.sh

if [ "$cmd" = table ]; then
  # one results.json per run; the final point is its 1000-traversal test at the run's own set (seed + 10000),
  # or with TABLE_SET=common at the common set (20000: only runs tested there, and no figure)
  case ${TABLE_SET:-own} in
    own) table=runs/compare_walker_table; plot=(--figure docs/compare_walker.png --also-plot success_rate --ylim 0 0.6) ;;
    common) table=runs/compare_walker_table_common; plot=() ;;
    *) echo "TABLE_SET: ${TABLE_SET} is not one of own, common" >&2; exit 2 ;;
  esac
  rm -rf "$table"
  # add NAME EVAL SRC...: the first SRC (a run here, else its kept copy) with EVAL's test (or its kept copy)
  add() {
    local name=$1 ev=$2 src
    shift 2
    if [ "${TABLE_SET:-own}" = common ] && ! tested "$ev" >/dev/null; then
      return  # not tested on the common set: its own short final evaluation is not that set
    fi
    for src in "$@"; do
      if [ -f "$src/results.json" ]; then
        python scripts/with_test_eval.py "$src/results.json" "$table/$name/results.json" "$ev/results.json" \
          "checkpoints/${ev#runs/}/results.json"
        return
      fi
    done
  }
  for s in 0 1 2 3 4; do
    e=$(EVAL_SETS=${TABLE_SET:-own} eval_seeds "$s" own)
    # SAIL: on-policy (issue 12's seeds; seed 1 is the shipped run, without a history) and bounded replay (issue 14)
    add "sail_seed$s" "runs/walker5/eval_seed${s}_eval$e" "runs/walker5/seed$s" "checkpoints/walker5/seed$s"
    add "sail_reuse_seed$s" "runs/reuse_walker/eval_r4_t0.25_seed${s}_eval$e" "runs/reuse_walker/r4_t0.25_seed$s" \
      "checkpoints/reuse_walker/r4_t0.25_seed$s"
    add "sail_reuse_tuned_seed$s" "runs/reuse_walker/eval_r4_t0.25_h0.1_seed${s}_eval$e" \
      "runs/reuse_walker/r4_t0.25_h0.1_seed$s" "checkpoints/reuse_walker/r4_t0.25_h0.1_seed$s"  # from the tuned BC
    for m in gail gail_scratch sqil_bc bc_tuned; do
      add "${m}_seed$s" "runs/compare_walker/eval_${m}_seed${s}_eval$e" "runs/compare_walker/${m}_seed$s" \
        "checkpoints/compare_walker/${m}_seed$s"
    done
  done
  python -m torchrl_sail.aggregate "$table" --compare --metric failure_rate --lower-better "${plot[@]}"
  exit 0
fi

for ms in $runs; do
  IFS=: read -r method seed <<< "$ms"
  run=runs/compare_walker/${method}_seed$seed
  kept=checkpoints/compare_walker/${method}_seed$seed
  if [ "$method:$seed" = gail:1 ] && [ ! -d "$kept" ]; then kept=checkpoints/gail_walker/seed1_lr5e-5_ep4; fi
  case $cmd in
    run)
      resume=$(restore_run "$run" "$kept")
      if finished "$run" "$method"; then echo "$method seed $seed: finished ($run/results.json)"; continue; fi
      echo "$method seed $seed: $( [ "$resume" = true ] && echo resuming || echo starting ) in $run"
      # shellcheck disable=SC2046
      resume_arg=resume="$resume"
      [ "$method" = bc_tuned ] && resume_arg=  # BC alone has nothing to resume
      sail $(common_for "$method") $(args_for "$method") seed="$seed" hydra.run.dir="$run" $resume_arg
      ;;
    eval)
      restore_run "$run" "$kept" >/dev/null
      finished "$run" "$method" || { echo "$method seed $seed: not finished ($run)"; continue; }
      algo=$(algo_of "$method")
      sets=$(eval_seeds "$seed" "own common")
      for eseed in $sets; do
        out=runs/compare_walker/eval_${method}_seed${seed}_eval$eseed
        if done=$(tested "$out"); then echo "$method seed $seed: evaluated at $eseed ($done)"; continue; fi
        policies="[bc,$algo]"
        if [ "$algo" = bc ]; then
          policies="[bc]"
        elif [ "${EVAL_BC:-test}" = reuse ]; then
          # BC's row is another run's test of the same seed and set, only if the two BC files are equal
          tested_bc "$run/bc_policy.pt" "$seed" "$eseed" || exit 1
          policies="[$algo]"
        fi
        ckpts=(domain.checkpoints.bc="$PWD/$run/bc_policy.pt")
        [ "$algo" = bc ] || ckpts+=("domain.checkpoints.$algo=$PWD/$run/${algo}_policy.pt")
        walker_eval "$out" "$seed" "$eseed" "$policies" "${ckpts[@]}"
      done
      ;;
    keep)
      [ -d "$run" ] || { echo "$method seed $seed: no run in $run"; continue; }
      kept=checkpoints/compare_walker/${method}_seed$seed
      algo=$(algo_of "$method")
      keep_run "$run" "$kept" checkpoint.pt bc_policy.pt "${algo}_policy.pt" results.json app.log fig3.png
      keep_evals checkpoints/compare_walker runs/compare_walker/eval_${method}_seed${seed}_eval*
      echo "$method seed $seed: kept in $kept ($(du -sh "$kept" | cut -f1))"
      ;;
    *) echo "usage: $0 run|eval|keep|table [METHOD:SEED ...]" >&2; exit 2 ;;
  esac
done
