"""The teachers' criteria of a policy: mean per-step jerk and action rate over deterministic rollouts.

    .venv/bin/python scripts/policy_criteria.py CHECKPOINT [--rollouts 32] [--seed 2027]

Prints one JSON object: the checkpoint, its task, the rollouts' success rate, and per criterion the
mean over rollouts of each trajectory's mean step score (higher is smoother), with its standard
error. These are the numbers `dexprefs simulate` reports per policy set (docs/results.md), here for
one checkpoint outside an iteration.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dexprefs.teachers.criteria import evaluate_criterion  # noqa: E402
from worker.training.ppo.checkpoints import load_checkpoint  # noqa: E402
from worker.training.ppo.collect import collect_trajectories  # noqa: E402

CRITERIA = ("jerk", "action_rate")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--rollouts", type=int, default=32)
    parser.add_argument("--seed", type=int, default=2027)
    args = parser.parse_args()
    torch.set_num_threads(1)
    task = load_checkpoint(args.checkpoint, with_optimizer=False).config.task
    with tempfile.TemporaryDirectory() as folder:
        rows = collect_trajectories(args.checkpoint, task, folder, args.rollouts, seed=args.seed)
        scores: dict[str, list[float]] = {name: [] for name in CRITERIA}
        for row in rows:
            with np.load(row["path"]) as arrays:
                trajectory = {key: arrays[key] for key in arrays.files}
            for name in CRITERIA:
                scores[name].append(float(evaluate_criterion(name, trajectory).mean()))
    out: dict[str, object] = {
        "checkpoint": str(args.checkpoint),
        "task": task,
        "rollouts": len(rows),
        "success_rate": float(np.mean([row["success"] for row in rows])),
    }
    for name, values in scores.items():
        v = np.asarray(values)
        out[name] = {"mean": float(v.mean()), "se": float(v.std(ddof=1) / np.sqrt(len(v)))}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
