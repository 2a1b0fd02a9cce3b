#!/usr/bin/env bash
# Run a command on a frozen copy of the package, so editing the checkout cannot break it midway.
#
#   scripts/frozen.sh COMMAND [ARGS...]     e.g. scripts/frozen.sh scripts/reuse_walker.sh run 8:2:::0.25
#
# An editable install imports torchrl_sail from the checkout whenever a process starts; a long chain of
# runs started while the package is being edited may then import half-edited modules (ImportError
# mid-chain). This copies torchrl_sail/ (its Hydra configs included) into a fresh folder under
# ${FROZEN_ROOT:-/tmp}, puts it first on PYTHONPATH and runs the command from the checkout, so every
# process of the command imports the copy. PYTHONSAFEPATH=1 keeps `python -m torchrl_sail.<module>` run
# from the checkout root from importing the checkout itself (the current folder would come first); the
# benchmarks, which put the checkout on sys.path on purpose, still import the checkout. The copy stays
# (its path is printed) until you delete it.
set -euo pipefail
[ $# -ge 1 ] || { sed -n 2,13p "$0" >&2; exit 2; }
cd "$(dirname "$0")/.."
snap=$(mktemp -d "${FROZEN_ROOT:-/tmp}/torchrl_sail_frozen.XXXXXX")
cp -r torchrl_sail "$snap/"
find "$snap" -name __pycache__ -type d -prune -exec rm -rf {} +
echo "frozen package: $snap/torchrl_sail ($(git rev-parse --short HEAD 2>/dev/null || echo 'no git')$(git diff --quiet 2>/dev/null || echo ', with uncommitted changes'))" >&2
export PYTHONPATH="$snap${PYTHONPATH:+:$PYTHONPATH}" PYTHONSAFEPATH=1
exec "$@"
