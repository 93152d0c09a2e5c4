#!/usr/bin/env bash
# The 12-member itch population of `hrirobust bench population`, co-optimised by the code at an
# earlier revision (one member per process, as it was) and by this checkout (batched groups),
# both with --jobs 2 and the same flags; prints wall and CPU seconds of each.
#   usage: bash docs/scripts/population_before_after.sh [OLD_REV] [STEPS]   (run from a checkout,
#   after `make install`; OLD_REV default 3e6f6aa, the last commit before issue 29; STEPS 121600)
set -euo pipefail
OLD=${1:-3e6f6aa}
STEPS=${2:-121600}
ROOT=$(git rev-parse --show-toplevel)
PY="$ROOT/.venv/bin/python"
WORK=$(mktemp -d)
trap 'git -C "$ROOT" worktree remove --force "$WORK/old" >/dev/null 2>&1 || true; rm -rf "$WORK"' EXIT
git -C "$ROOT" worktree add --detach "$WORK/old" "$OLD" >/dev/null
"$PY" - "$WORK/pop.yaml" <<'PYEOF'
import sys
from hrirobust.bench.population import SPEC
open(sys.argv[1], "w").write(SPEC)
PYEOF
FLAGS=(--population "$WORK/pop.yaml" --steps "$STEPS" --num-envs 16 --set ppo.n_steps=200
       --set ppo.minibatch_size=512 --set ppo.hidden=64,64 --set ppo.max_log_std_start=-1.5
       --set ppo.max_log_std=-1.5 --eval-episodes 16 --jobs 2 --format json)
for side in old new; do
  if [ "$side" = old ]; then SRC="$WORK/old"; else SRC="$ROOT"; fi
  /usr/bin/time -f "$side: wall %e s, cpu %U+%S s" env PYTHONPATH="$SRC" "$PY" -m hrirobust.cli.main \
    human-cooptimize "${FLAGS[@]}" --out "$WORK/$side" > "$WORK/$side.json"
done
