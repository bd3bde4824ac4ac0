#!/usr/bin/env bash
# How far a task-only fine-tune moves a converged HandOver policy, and whether it keeps its success,
# at two learning rates and two batch sizes (docs/experiments/2026-12-22-finetune-stability).
#
#     scripts/finetune_stability.sh [RUN_DIR]
#
# Trains one original (the science study's recipe: cpu preset, std 0.8 -> 0.1, lr 3e-4 -> 0 over
# 1.5M env steps, success bonus 1), then fine-tunes its last checkpoint for 0.2M env steps with the
# study's fine-tuning settings (std 0.1, lr annealed to 0, the bonus on) at lr 3e-5 / 1e-4 with 64
# envs (512 transitions per update) and 1e-4 / 3e-4 with 256 envs (2048). Each result is scored on
# 256 fresh episodes (dexprefs evaluate) and by the two teachers' criteria on 32 deterministic
# rollouts (scripts/policy_criteria.py). Two more start from the original's Adam moments as well as
# its weights (init_optimizer), and one at 256 envs trains 0.8M env steps. Rerun after a kill: each step resumes or is skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
R=${1:-runs/finetune-stability}
mkdir -p "$R"
T=".venv/bin/dexprefs train"
$T --task HandOver --env-steps 1500000 --preset cpu --seed 2 --out "$R/orig" \
  --set final_noise_std=0.1 --set anneal_lr=true --set success_bonus=1.0 > "$R/orig.log" 2>&1
ORIG="$R/orig/checkpoints/$(ls "$R/orig/checkpoints" | tail -n 1)"
[ -s "$R/orig-eval.jsonl" ] || .venv/bin/dexprefs evaluate "$ORIG" --episodes 256 > "$R/orig-eval.jsonl"
[ -s "$R/orig-criteria.json" ] || .venv/bin/python scripts/policy_criteria.py "$ORIG" > "$R/orig-criteria.json"

finetune() {  # NAME LR ENVS [MORE --set ...]
  local name=$1 lr=$2 envs=$3
  shift 3
  $T --task HandOver --env-steps "${STEPS:-200000}" --preset cpu --seed 5 --out "$R/$name" --init-from "$ORIG" \
    --set init_noise_std=0.1 --set final_noise_std=0.1 --set anneal_lr=true --set success_bonus=1.0 \
    --set learning_rate="$lr" --set num_envs="$envs" "$@" --eval-every 50000 > "$R/$name.log" 2>&1
  local last="$R/$name/checkpoints/$(ls "$R/$name/checkpoints" | tail -n 1)"
  [ -s "$R/$name-eval.jsonl" ] || .venv/bin/dexprefs evaluate "$last" --episodes 256 > "$R/$name-eval.jsonl"
  [ -s "$R/$name-criteria.json" ] || .venv/bin/python scripts/policy_criteria.py "$last" > "$R/$name-criteria.json"
}
finetune lr3e-5-e64 3e-5 64 &
finetune lr1e-4-e64 1e-4 64 &
wait
finetune lr1e-4-e256 1e-4 256 &
finetune lr3e-4-e256 3e-4 256 &
wait
finetune lr1e-4-e64-adam 1e-4 64 --set init_optimizer=true &  # the original's Adam moments
finetune lr3e-4-e256-adam 3e-4 256 --set init_optimizer=true &
wait
# As many updates as lr1e-4-e64 (391 iterations) at 256 envs: batch noise or the distance moved?
STEPS=800000 finetune lr1e-4-e256-long 1e-4 256
echo "done: $R"
