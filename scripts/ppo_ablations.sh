#!/usr/bin/env bash
# The HandOver ablations of docs/ppo.md: `dexprefs train` runs from the cpu preset, two at a time.
# The paper preset's row is `dexprefs train --task HandOver --env-steps 100000 --preset paper`.
#   scripts/ppo_ablations.sh OUT_ROOT [NAME ...]     (no NAME: all; STEPS=500000 SEED=0 PARALLEL=2)
# Each run is resumable: started again with the same OUT_ROOT, the study continues where it stopped.
set -euo pipefail
root=${1:?usage: scripts/ppo_ablations.sh OUT_ROOT [NAME ...]}
shift
export STEPS=${STEPS:-500000} SEED=${SEED:-0} ROOT=$root
# Names are the rows of docs/ppo.md's ablation table. The first round varied one thing at a time
# from the preset as it then was, with 5 epochs (FIVE); `epochs2` is today's preset itself.
FIVE="--set num_epochs=5"
declare -A runs=(
  [epochs2]=""
  [cpu_5_epochs]="$FIVE"
  [adaptive]="$FIVE --set adaptive_lr=true"
  [lr1e-3]="$FIVE --set learning_rate=1e-3"
  [lr1e-4]="$FIVE --set learning_rate=1e-4"
  [bootstrap]="$FIVE --set bootstrap_truncated=true"
  [gamma099]="$FIVE --set gamma=0.99"
  [mb2]="$FIVE --set num_minibatches=2"
  [mb8]="$FIVE --set num_minibatches=8"
  [envs32]="$FIVE --set num_envs=32"
  [envs256]="$FIVE --set num_envs=256"
  [std05]="$FIVE --set init_noise_std=0.5"
  [anneal]="--set anneal_lr=true"
)
names=("$@")
[ ${#names[@]} -gt 0 ] || names=("${!runs[@]}")
for name in "${names[@]}"; do
  [ -n "${runs[$name]+x}" ] || { echo "unknown ablation: $name" >&2; exit 2; }
done
mkdir -p "$root"
one() {
  local name=$1; shift
  .venv/bin/dexprefs train --task HandOver --env-steps "$STEPS" --preset cpu --seed "$SEED" \
    --out "$ROOT/$name" "$@" > "$ROOT/$name.log" 2>&1
  echo "$name $(tail -1 "$ROOT/$name.log")"
}
export -f one
for name in "${names[@]}"; do printf '%s %s\n' "$name" "${runs[$name]}"; done |
  xargs -P "${PARALLEL:-2}" -d '\n' -n 1 bash -c 'set -- $1; one "$@"' _
