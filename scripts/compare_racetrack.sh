#!/usr/bin/env bash
# The racetrack comparison of issue 13 (part 4): SAIL, GAIL (both rewards) from the supervised start, and
# one GAIL run from scratch, on the same 100 demonstrations and SAIL's budget (about 1.15M frames), then
# the table and the figure. About 6 min per GAIL run and 3 min per SAIL run on a quiet 2-core machine.
#
#   scripts/compare_racetrack.sh [ROOT] [SEEDS]      (defaults: runs/compare_racetrack, "0,1,2")
set -euo pipefail
cd "$(dirname "$0")/.."
root=${1:-runs/compare_racetrack}
seeds=${2:-0,1,2}
quiet="trainer.progress=false"
[ -d "$root/gail" ] || sail -m domain=racetrack algo=gail algo.reward=logit,survival seed="$seeds" $quiet hydra.sweep.dir="$root/gail"
[ -d "$root/sail" ] || sail -m domain=racetrack algo=sail seed="$seeds" $quiet hydra.sweep.dir="$root/sail"
[ -d "$root/gail_scratch" ] || sail -m domain=racetrack algo=gail algo.start=scratch seed=0 $quiet hydra.sweep.dir="$root/gail_scratch"
# the upper reference: DAgger asks the oracle for the action in every visited state (5000 rounds x 20 episodes)
[ -d "$root/dagger" ] || sail -m domain=racetrack algo=dagger seed="$seeds" $quiet hydra.sweep.dir="$root/dagger"
python -m torchrl_sail.aggregate "$root" --compare --budget-method sail --figure docs/compare_racetrack.png --ylim 2.5 4.9
