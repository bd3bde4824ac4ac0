#!/usr/bin/env bash
# The HandOver ablations of docs/ppo.md: `dexprefs train` runs from the cpu preset, two at a time.
#   scripts/ppo_ablations.sh OUT_ROOT [NAME ...]     (no NAME: all; STEPS=500000 SEED=0 PARALLEL=2)
# Each run is resumable: started again with the same OUT_ROOT, the study continues where it stopped.
set -euo pipefail
root=${1:?usage: scripts/ppo_ablations.sh OUT_ROOT [NAME ...]}
shift
export STEPS=${STEPS:-500000} SEED=${SEED:-0} ROOT=$root
declare -A runs=(
  [cpu]=""
  [adaptive]="--set adaptive_lr=true"
  [adaptive_kl008]="--set adaptive_lr=true --set desired_kl=0.008"
  [lr1e-3]="--set learning_rate=1e-3"
  [lr1e-4]="--set learning_rate=1e-4"
  [bootstrap]="--set bootstrap_truncated=true"
  [gamma099]="--set gamma=0.99"
  [mb2]="--set num_minibatches=2"
  [mb8]="--set num_minibatches=8"
  [epochs2]="--set num_epochs=2"
  [envs32]="--set num_envs=32"
  [envs256]="--set num_envs=256"
  [envs256_adaptive]="--set num_envs=256 --set adaptive_lr=true"
  [rollout16]="--set rollout_steps=16"
  [no_obs_norm]="--set normalize_obs=false"
  [std05]="--set init_noise_std=0.5"
  [paper_nets]="--set actor_hidden=[1024,1024,512] --set critic_hidden=[1024,1024,512]"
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
