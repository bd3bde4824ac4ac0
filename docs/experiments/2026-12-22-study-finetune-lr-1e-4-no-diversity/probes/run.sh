#!/bin/bash
# Task-only fine-tunes at lr 1e-4 with the originals' Adam moments, from the study's mid-schedule
# checkpoints: the study's std 0.1 against the checkpoint's own std, held constant.
# Usage: probes/run.sh D OUT   (D: the study's folder, OUT: where the runs go); from the repository root.
set -euo pipefail
D=$1 OUT=$2
run() { # name checkpoint std
  .venv/bin/dexprefs train --task HandOver --env-steps 200000 --preset cpu --seed 5 --out "$OUT/$1" \
    --init-from "$2" --set init_noise_std="$3" --set final_noise_std="$3" --set anneal_lr=true \
    --set success_bonus=1.0 --set learning_rate=1e-4 --set init_optimizer=true \
    --eval-every 50000 --eval-episodes 128
}
run s0-std0.42 "$D/artifacts/policies/1/checkpoints/iter_001600" 0.418
run s2-std0.1 "$D/artifacts/policies/3/checkpoints/iter_002000" 0.1
run s2-std0.32 "$D/artifacts/policies/3/checkpoints/iter_002000" 0.322
