#!/usr/bin/env bash
# A first, untuned look at the peers on a second domain (issue 13): Pendulum-v1 from 2 scripted-expert
# episodes (expert return about -243), SAIL and GAIL from the same BC start, about 102k frames each,
# 3 seeds; then the table and the figure. About 2.5 min a run on a 2-core machine.
#
#   scripts/compare_pendulum.sh [ROOT] [SEEDS]      (defaults: runs/compare_pendulum, "0,1,2")
set -euo pipefail
cd "$(dirname "$0")/.."
root=${1:-runs/compare_pendulum}
seeds=${2:-0,1,2}
demos=$PWD/runs/demos/pendulum2
[ -d "$demos" ] || python scripts/make_gym_demos.py --env Pendulum-v1 --episodes 2 --out "$demos"
common="domain=gym demos.path=$demos eval.episodes=50 trainer.progress=false"
[ -d "$root/gail" ] || sail -m $common algo=gail seed="$seeds" hydra.sweep.dir="$root/gail"
# SAIL's gym defaults (policy_lr 1e-5, 200 iterations) barely move the policy here: lr 1e-3 and 512
# iterations (102k frames, GAIL's budget) is the one other setting tried
[ -d "$root/sail" ] || sail -m $common algo=sail seed="$seeds" trainer.iterations=512 trainer.eval_interval=128 \
  algo.policy_lr=1e-3 hydra.sweep.dir="$root/sail"
python -m torchrl_sail.aggregate "$root" --compare --metric return_mean --figure docs/compare_pendulum.png
