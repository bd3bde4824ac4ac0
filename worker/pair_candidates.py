"""The pairs an iteration's train batch is drawn from: candidates of the same task and different
policies, a uniform draw over them, and whether an RM chooses instead (``worker.pair_selection``):
the parent's, or in an iteration without one the RM of a uniform warm-up batch."""

from __future__ import annotations

import random
from collections.abc import Sequence
from typing import Any

from sqlalchemy.orm import Session

from server.db.models import Iteration, RewardModel, RewardModelStatus
from server.repositories import iterations as repo
from worker.checkpoint_selection import selected_checkpoint_ids


def candidate_pairs(
    trajectories: Sequence[tuple[int, str, int]],
    tasks: list[str],
    previous: Sequence[tuple[int, str, int]] = (),
) -> dict[str, list[tuple[int, int]]]:
    """Per task, every pair ``(a, b)`` of trajectory ids of that task and different policies from
    ``(trajectory_id, task, policy_id)`` rows, each once.

    ``previous`` (the parent iteration's rows) adds candidates ``(new, previous)``, never two
    previous ones: the RM then also learns how the fine-tuned policies compare with the policies
    they came from, which is where an exploited RM is wrong."""
    candidates: dict[str, list[tuple[int, int]]] = {}
    for task in tasks:
        rows = [(tid, pid) for tid, t, pid in trajectories if t == task]
        old = [(tid, pid) for tid, t, pid in previous if t == task]
        candidates[task] = [(a, b) for i, (a, pa) in enumerate(rows) for b, pb in rows[i + 1 :] if pa != pb]
        candidates[task] += [(a, b) for a, pa in rows for b, pb in old if pa != pb]
    return candidates


def sample_pairs(
    trajectories: list[tuple[int, str, int]],
    tasks: list[str],
    n_pairs: int,
    seed: int,
    previous: Sequence[tuple[int, str, int]] = (),
) -> list[tuple[str, int, int]]:
    """``n_pairs`` of the :func:`candidate_pairs` as ``(task, a, b)``, drawn uniformly, spread
    evenly over the tasks, without repeats."""
    rng = random.Random(seed)
    candidates = candidate_pairs(trajectories, tasks, previous)
    for task in tasks:
        rng.shuffle(candidates[task])
    pairs: list[tuple[str, int, int]] = []
    while len(pairs) < n_pairs and any(candidates.values()):
        for task in tasks:
            if candidates[task] and len(pairs) < n_pairs:
                a, b = candidates[task].pop()
                pairs.append((task, a, b))
    return pairs


def labelled_tasks(config: dict[str, Any]) -> list[str]:
    """The iteration's tasks whose trajectories its train batches pair: ``tasks`` less
    ``unseen_tasks``."""
    unseen = set(config.get("unseen_tasks") or ())
    return [task for task in config["tasks"] if task not in unseen]


def _rows(trajectories: list[Any]) -> list[tuple[int, str, int]]:
    return [(t.id, t.task, t.policy_id) for t in trajectories if t.policy_id is not None]


def train_candidate_rows(
    session: Session, iteration: Iteration
) -> tuple[list[tuple[int, str, int]], list[tuple[int, str, int]]]:
    """The ``(trajectory_id, task, policy_id)`` rows an iteration's train pairs are made of: its
    own collected trajectories, and with ``compare_with_parent`` its parent's (else none)."""
    rows = _rows(repo.trajectories_of_checkpoints(session, selected_checkpoint_ids(iteration.config)))
    previous: list[tuple[int, str, int]] = []
    if iteration.config.get("compare_with_parent") and iteration.parent_id is not None:
        parent = repo.by_id(session, iteration.parent_id)
        assert parent is not None
        previous = _rows(repo.trajectories_of_checkpoints(session, selected_checkpoint_ids(parent.config)))
    return rows, previous


def scored_selection(session: Session, iteration: Iteration) -> RewardModel | None:
    """The parent's ready RM when the iteration chooses its pairs by score (``pair_selection``
    ``disagreement`` or ``entropy``); None when it draws them uniformly (also without a parent RM)."""
    if iteration.config.get("pair_selection", "uniform") == "uniform" or iteration.parent_id is None:
        return None
    parent_rm = repo.reward_model_of(session, iteration.parent_id)
    return parent_rm if parent_rm is not None and parent_rm.status == RewardModelStatus.ready else None


def warmup_pairs(session: Session, iteration: Iteration) -> int | None:
    """With a scored ``pair_selection`` but no parent RM to score with (iteration 1): the size of
    the uniform warm-up batch, ``round(uniform_share * pairs_per_batch)`` (at least 1), whose
    labels train the RM that chooses the other pairs. None when there is no warm-up: a uniform
    selection, a parent RM that scores, or a uniform share that already fills the batch."""
    config = iteration.config
    if (
        config.get("pair_selection", "uniform") == "uniform"
        or scored_selection(session, iteration) is not None
    ):
        return None
    total = int(config["pairs_per_batch"])
    warmup = max(1, round(float(config.get("uniform_share", 0.25)) * total))
    return warmup if warmup < total else None
