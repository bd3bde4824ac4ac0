#!/bin/bash
# Task-only fine-tunes outside the iteration from the study's three collected originals, with the
# adaptive-KL lr (Bi-DexHands' schedule, desired KL 0.016) instead of a fixed lr 1e-4.
# Usage: probes/run.sh STUDY_DIR OUT_PREFIX   (STUDY_DIR: the simulate run's folder, $D)
set -eu
D=$1; OUT=$2
for spec in "1 iter_002800" "2 iter_002400" "3 iter_002930"; do
  set -- $spec
  .venv/bin/dexprefs train --task HandOver --env-steps 200000 --preset cpu --seed 5 --out $OUT-p$1 \
    --init-from $D/artifacts/policies/$1/checkpoints/$2 --set noise_std_from_start=true \
    --set adaptive_lr=true --set anneal_lr=false --set learning_rate=1e-5 --set lr_min=1e-6 --set lr_max=1e-4 \
    --set desired_kl=0.016 --set success_bonus=1.0 --set init_optimizer=true \
    --eval-every 50000 --eval-episodes 128
done
