"""What ``dexprefs simulate`` measures on the exported batches: the RM's held-out accuracy against a
teacher's criterion, each teacher's preference, and each criterion per policy set and per policy."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from dexprefs.simulate.client import ExportedBatch


def trajectory_rm_scores(model_dir: Path, arrays: dict[int, dict[str, np.ndarray]]) -> dict[int, float]:
    """Mean per-step r_HF of each trajectory under the RM saved in ``model_dir``."""
    from worker.training.rm.export import load_reward_model
    from worker.training.rm.model import step_rewards

    model = load_reward_model(model_dir)
    return {tid: float(step_rewards(model, a["joint_pos"], a["actions"]).mean()) for tid, a in arrays.items()}


def heldout_accuracy(
    trajectories: dict[int, dict[str, Any]],
    criterion_scores: dict[int, float],
    rm_scores: dict[int, float],
    trained_pairs: set[frozenset[int]],
    same_policy: bool | None = None,
) -> tuple[float | None, int]:
    """Fraction of held-out same-task pairs (not in ``trained_pairs``, criterion not tied) where the
    RM's mean score orders the two trajectories as the criterion does; and the number of pairs.

    ``same_policy`` True keeps only pairs of one policy's rollouts (never served as train pairs:
    those are of different policies, ``worker.pair_candidates.candidate_pairs``), False only pairs of two policies, None both.
    """
    by_task: dict[str, list[int]] = defaultdict(list)
    for tid, row in trajectories.items():
        by_task[row["task"]].append(tid)
    agree = total = 0
    for ids in by_task.values():
        ids.sort()
        for i, a in enumerate(ids):
            for b in ids[i + 1 :]:
                if frozenset((a, b)) in trained_pairs:
                    continue
                if same_policy is not None and same_policy != (
                    trajectories[a]["policy_id"] == trajectories[b]["policy_id"]
                ):
                    continue
                truth = np.sign(criterion_scores[a] - criterion_scores[b])
                if truth == 0:
                    continue
                total += 1
                agree += int(np.sign(rm_scores[a] - rm_scores[b]) == truth)
    return (agree / total if total else None), total


def preference_of(labels: list[dict[str, Any]], batch: ExportedBatch, labeler: str | None) -> dict[str, Any]:
    """Fractions of eval labels (of one labeler, or all) preferring the fine-tuned trajectory
    (``policy_rm``, whatever the fine-tuning reward), the original, or neither."""
    counts = {"policy_rm": 0, "original": 0, "not_sure": 0}
    for label in labels:
        if labeler is not None and label["labeler"] != labeler:
            continue
        preferred = label["preferred_trajectory_id"]
        if preferred is None:
            counts["not_sure"] += 1
            continue
        kind = batch.policies[batch.trajectories[preferred]["policy_id"]]["kind"]
        counts["original" if kind == "original" else "policy_rm"] += 1
    n = sum(counts.values())
    decisive = counts["policy_rm"] + counts["original"]
    return {
        "labels": n,
        **{k: (v / n if n else None) for k, v in counts.items()},
        "decisive": decisive,
        "p_one_sided": binomial_p_at_least(counts["policy_rm"], decisive) if decisive else None,
    }


def binomial_p_at_least(k: int, n: int) -> float:
    """One-sided binomial test of the fine-tuned side against a fair coin on the decisive labels:
    ``P(X >= k)`` for ``X ~ Binomial(n, 1/2)``, i.e. ``sum_{i=k}^{n} C(n, i) / 2^n`` (exact)."""
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    return float(sum(math.comb(n, i) for i in range(k, n + 1)) / 2**n)


def criterion_by_set(batch: ExportedBatch, scores: dict[int, float]) -> list[dict[str, Any]]:
    """Mean and std of a teacher's score per policy set (task, kind, iteration) of the trajectories."""
    groups: dict[tuple[str, str, int | None], list[float]] = defaultdict(list)
    for tid, row in batch.trajectories.items():
        policy = batch.policies.get(row["policy_id"], {})
        groups[(row["task"], policy.get("kind", "?"), policy.get("iteration_id"))].append(scores[tid])
    return [
        {
            "task": task,
            "kind": kind,
            "iteration_id": it,
            "mean": float(np.mean(v)),
            "std": float(np.std(v)),
            "trajectories": len(v),
        }
        for (task, kind, it), v in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] or 0))
    ]


def criterion_by_policy(batch: ExportedBatch, scores: dict[int, float]) -> list[dict[str, Any]]:
    """A teacher's score per policy (mean, standard error, trajectories) with its parent and seed,
    so that each fine-tuned policy can be read against the policy it started from, and the children
    of one original in two chains (a fine-tune keeps its parent's seed) against each other."""
    groups: dict[int, list[float]] = defaultdict(list)
    for tid, row in batch.trajectories.items():
        groups[row["policy_id"]].append(scores[tid])
    rows = []
    for policy_id, values in sorted(groups.items()):
        policy = batch.policies.get(policy_id, {})
        rows.append(
            {
                "policy_id": policy_id,
                "parent_id": policy.get("parent_id"),
                "seed": policy.get("seed"),
                "task": policy.get("task"),
                "kind": policy.get("kind", "?"),
                "iteration_id": policy.get("iteration_id"),
                "mean": float(np.mean(values)),
                "sem": float(np.std(values) / np.sqrt(len(values))),
                "trajectories": len(values),
            }
        )
    return rows
