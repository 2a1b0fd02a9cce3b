# Shared by walker_seeds.sh and reuse_walker.sh (sourced): runs in runs/ that survive a fresh checkout
# through a committed copy in checkpoints/, and their 1000-traversal evaluation.

# restore_run RUN KEPT: bring back a kept run (finished, or with its checkpoint) into RUN; prints
# "true" when RUN then has a checkpoint to resume from, else "false".
restore_run() {
  local run=$1 kept=$2
  if [ ! -f "$run/results.json" ] && [ -f "$kept/results.json" ]; then mkdir -p "$run" && cp -r "$kept/." "$run/"; fi
  mkdir -p "$run"
  if [ ! -f "$run/checkpoint.pt" ] && [ -f "$kept/checkpoint.pt" ]; then cp -r "$kept/." "$run/"; fi
  if [ -f "$run/checkpoint.pt" ]; then echo true; else echo false; fi
}

# keep_run RUN KEPT FILE...: copy FILEs (each atomically) and the .hydra, logs and policies folders
# of RUN into KEPT. KEPT is committed to git, so a FILE over KEEP_MAX_MB (default 16) is not copied and
# is named on stderr (e.g. SQIL's checkpoint.pt, which holds its replay buffer: about 65 MB); a run
# without its checkpoint in KEPT resumes only from RUN.
keep_run() {
  local run=$1 kept=$2 f d
  shift 2
  mkdir -p "$kept"
  for f in "$@"; do
    [ -f "$run/$f" ] || continue
    if [ "$(stat -c %s "$run/$f")" -gt $((${KEEP_MAX_MB:-16} * 1024 * 1024)) ]; then
      echo "keep_run: $run/$f not kept ($(du -h "$run/$f" | cut -f1), over KEEP_MAX_MB=${KEEP_MAX_MB:-16})" >&2
      continue
    fi
    cp "$run/$f" "$kept/$f.tmp" && mv "$kept/$f.tmp" "$kept/$f"
  done
  for d in .hydra logs policies; do
    if [ -d "$run/$d" ]; then rm -rf "$kept/$d" && cp -r "$run/$d" "$kept/$d"; fi
  done
}

# keep_evals KEPT_ROOT EVAL_DIR...: copy each EVAL_DIR's results.json (a 1000-traversal test) into
# KEPT_ROOT/<its folder name>/ (each atomically); folders without one are skipped.
keep_evals() {
  local root=$1 d
  shift
  for d in "$@"; do
    if [ -f "$d/results.json" ]; then
      mkdir -p "$root/${d##*/}" && cp "$d/results.json" "$root/${d##*/}/results.json.tmp" &&
        mv "$root/${d##*/}/results.json.tmp" "$root/${d##*/}/results.json"
    fi
  done
}

# eval_seeds SEED DEFAULT: the evaluation seeds of EVAL_SETS (else DEFAULT), a list of "own" (SEED + 10000) and
# "common" (20000, one unseen set for every run); an unknown name is an error.
eval_seeds() {
  local which
  for which in ${EVAL_SETS:-$2}; do
    case $which in own) echo $(($1 + 10000)) ;; common) echo 20000 ;;
      *) echo "EVAL_SETS: $which is not one of own, common" >&2; return 2 ;; esac
  done
}

# tested OUT: prints OUT/results.json or its kept copy under checkpoints/ (a test done here or in an earlier
# session) and is true when one exists.
tested() {
  local d
  for d in "$1" "checkpoints/${1#runs/}"; do
    if [ -f "$d/results.json" ]; then echo "$d/results.json"; return 0; fi
  done
  return 1
}

# walker_eval OUT SEED EVAL_SEED POLICIES [OVERRIDE ...]: mode=eval of the walker policies POLICIES (e.g.
# "[bc,sail]") on 1000 noisy traversals at evaluation seed EVAL_SEED, no training, into OUT/results.json;
# the OVERRIDEs name their checkpoints (domain.checkpoints.NAME=PATH).
walker_eval() {
  local out=$1 seed=$2 eseed=$3 policies=$4
  shift 4
  sail domain=walker algo=sail mode=eval seed="$seed" eval.episodes=1000 eval.seed="$eseed" \
    "domain.eval_policies=$policies" "$@" trainer.progress=false hydra.run.dir="$out"
}

# same_policy_file A B: true when the two saved policies (torch.save'd dicts) are equal tensor for tensor, their
# "meta" entries (how and when each file was written) aside (equal tensors need not give equal files)
same_policy_file() {
  python - "$1" "$2" <<'PY'
import sys
import torch
a, b = (torch.load(f, weights_only=True) for f in sys.argv[1:3])
for d in (a, b):
    if isinstance(d, dict):
        d.pop("meta", None)
def equal(x, y):
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(equal(x[k], y[k]) for k in x)
    if isinstance(x, torch.Tensor):
        return isinstance(y, torch.Tensor) and x.dtype == y.dtype and torch.equal(x, y)
    return x == y
sys.exit(0 if equal(a, b) else 1)
PY
}

# same_bc BC_FILE OTHER_BC EVAL_RESULTS: true when EVAL_RESULTS (a walker test) has a BC row and OTHER_BC, the
# BC it tested, equals BC_FILE tensor for tensor (BC is deterministic given the seed); a test's BC row can then
# stand for BC_FILE's (EVAL_BC=reuse)
same_bc() {
  [ -f "$2" ] && [ -f "$3" ] || return 1
  local same=equals tested=has
  same_policy_file "$1" "$2" || same="differs from"
  python -c 'import json, sys; sys.exit(0 if "bc" in json.load(open(sys.argv[1])).get("policies", {}) else 1)' "$3" ||
    tested="has no"
  echo "EVAL_BC=reuse: $1 $same $2; $3 $tested BC test"
  [ "$same" = equals ] && [ "$tested" = has ]
}

# tested_bc BC_FILE SEED EVAL_SEED: true (and names it) when a walker test at EVAL_SEED of another run of
# training seed SEED, here or kept (GAIL's, tuned BC's, on-policy SAIL's in walker5, a replay run's), has a BC row for a
# file equal to BC_FILE; EVAL_BC=reuse then tests only the method's own policy
tested_bc() {
  local bc=$1 seed=$2 eseed=$3 dir ev name
  for dir in runs/compare_walker checkpoints/compare_walker; do
    for name in gail bc_tuned; do  # bc_tuned: the tuned BC start (domain.bc_holdout) of SAIL's _hHOLDOUT runs
      same_bc "$bc" "$dir/${name}_seed$seed/bc_policy.pt" "$dir/eval_${name}_seed${seed}_eval$eseed/results.json" &&
        return 0
    done
  done
  for dir in runs/walker5 checkpoints/walker5; do
    same_bc "$bc" "$dir/seed$seed/bc_policy.pt" "$dir/eval_seed${seed}_eval$eseed/results.json" && return 0
  done
  for ev in runs/reuse_walker/eval_*_seed${seed}_eval$eseed checkpoints/reuse_walker/eval_*_seed${seed}_eval$eseed; do
    name=${ev##*/eval_}
    same_bc "$bc" "${ev%/*}/${name%_seed*}_seed$seed/bc_policy.pt" "$ev/results.json" && return 0
  done
  echo "EVAL_BC=reuse: no walker test at $eseed has a BC row for a file equal to $bc; run without EVAL_BC" >&2
  return 1
}

# eval_run RUN OUT SEED EVAL_SEED: RUN's BC and SAIL policies through walker_eval.
eval_run() {
  walker_eval "$2" "$3" "$4" "[bc,sail]" domain.checkpoints.bc="$PWD/$1/bc_policy.pt" \
    domain.checkpoints.sail="$PWD/$1/sail_policy.pt"
}

# eval_best RUN OUT SEED EVAL_SEED [FINAL_TEST]: choose RUN's best policy snapshot by its training-time
# evaluations (python -m torchrl_sail.best_snapshot: highest success rate over a window of 3 evaluations) and
# run it through walker_eval (policies.sail_best in OUT/results.json). When the rule chose the final iterate
# (its snapshot equal to RUN/sail_policy.pt, tensor for tensor) and FINAL_TEST, a walker test of that policy
# on the same traversals, has its "sail" row, that row is copied as sail_best instead of testing it again
# (OUT/results.json then names it in "copied_from").
eval_best() {
  python -m torchrl_sail.best_snapshot "$1"
  if [ -n "${5:-}" ] && [ -f "$5" ] && same_policy_file "$1/sail_best_policy.pt" "$1/sail_policy.pt" &&
     python - "$1" "$5" "$2" <<'PY'
import json, os, sys
run, final_test, out = sys.argv[1:4]
best = json.load(open(os.path.join(run, "best_snapshot.json")))
test = json.load(open(final_test))
if best["iteration"] != best["last_iteration"] or "sail" not in test.get("policies", {}):
    sys.exit(1)
for key in ("policies", "checkpoints"):  # the final test's "sail" entries, relabelled; its config stays as run
    if isinstance(test.get(key), dict) and "sail" in test[key]:
        test[key] = {"sail_best": test[key]["sail"]}
if "sail" in test:
    test["sail_best"] = test.pop("sail")
test["copied_from"] = final_test
os.makedirs(out, exist_ok=True)
with open(os.path.join(out, ".results.json.tmp"), "w") as f:
    json.dump(test, f, indent=2)
os.replace(os.path.join(out, ".results.json.tmp"), os.path.join(out, "results.json"))
print(f"best snapshot = the final iterate (iteration {best['iteration']}): its test {final_test} copied to {out}")
PY
  then return 0; fi
  walker_eval "$2" "$3" "$4" "[sail_best]" domain.checkpoints.sail_best="$PWD/$1/sail_best_policy.pt"
}
