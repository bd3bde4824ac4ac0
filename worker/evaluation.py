"""The analysis of an evaluated iteration (docs/results.md; docs/iterations.md): what the report needs from torch and sklearn.

:func:`evaluate_iteration` writes ``iteration.results["evaluation"]``:

- ``reward_model_id``: the RM that judged the trajectories: the iteration's own when ready, else
  its parent iteration's (the one that fine-tuned its policies);
- ``trajectory_scores`` ``{trajectory_id: mean over steps t of r_HF(tau_t)}``, the per-step reward
  of :func:`worker.training.rm.model.step_rewards` (window ending at t, mean over hands), for every
  trajectory of the eval and train batches and of the selected checkpoints of the iteration's
  policies and of their ``original`` root ancestors;
- ``policy_scores`` ``{policy_id: mean of its trajectories' scores}``;
- ``diversity``: per task and policy kind, the mean pairwise distance between trajectories of
  different policies (:mod:`worker.reports.diversity`), and per task one t-SNE PNG of the states
  coloured by policy at ``reports/iteration-{id}/tsne-{task}.png`` in the artifact store;
- ``skipped_trajectories`` (arrays missing from the store) and ``finished_at``.

Running it twice writes the same content again (t-SNE is seeded); only ``finished_at`` moves.
The thin Celery task is ``worker/tasks/evaluation.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import FINETUNED_KINDS, BatchPurpose, PolicyKind
from server.db.session import Database
from server.repositories import iterations as repo

EVALUATE = "iteration.evaluate"
Progress = Callable[[int, int], None]
KINDS = tuple(kind.value for kind in PolicyKind)


@dataclass(frozen=True)
class _Member:
    """A policy of the evaluation: the iteration's own, or an original root ancestor."""

    id: int
    task: str
    kind: str
    seed: int
    checkpoint_id: int | None


@dataclass(frozen=True)
class _Row:
    id: int
    task: str
    policy_id: int | None
    npz_path: str


def tsne_path(iteration_id: int, task: str) -> str:
    """Artifact-store path of an iteration's t-SNE PNG of one task."""
    return f"reports/iteration-{iteration_id}/tsne-{task}.png"


def mean_step_reward(model: Any, joint_pos: np.ndarray, actions: np.ndarray) -> float:
    """Mean over the trajectory's steps of the per-step reward r_HF(tau_t) of the RM."""
    from worker.training.rm.model import step_rewards

    return float(step_rewards(model, joint_pos, actions).mean())


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None


def _members(session: Any, iteration_id: int) -> list[_Member]:
    own = repo.policies_of(session, iteration_id)
    policies = {p.id: p for p in own}
    for policy in own:
        if policy.kind in FINETUNED_KINDS:
            root = repo.root_original(session, policy)
            policies.setdefault(root.id, root)
    return [
        _Member(p.id, p.task, p.kind.value, p.seed, repo.selected_checkpoint_id(session, p))
        for p in sorted(policies.values(), key=lambda p: (p.task, p.kind.value, p.seed, p.id))
    ]


def evaluate_iteration(
    db: Database, store: ArtifactStore, iteration_id: int, progress: Progress | None = None
) -> dict[str, Any]:
    """Score, measure and plot the iteration's trajectories; store and return ``results.evaluation``."""
    from worker.reports.diversity import diversity_report, plot_tsne, tsne_embedding
    from worker.training.rm.export import load_reward_model

    with db.session() as session:
        iteration = repo.by_id(session, iteration_id)
        if iteration is None:
            raise ValueError(f"iteration {iteration_id} does not exist")
        reward_model = repo.ready_reward_model(session, iteration)
        if reward_model is None or not reward_model.path:
            raise ValueError(
                f"iteration {iteration_id} has no ready reward model, nor has its parent: nothing to score with"
            )
        rm_id, rm_path = reward_model.id, reward_model.path
        tasks = list(iteration.config.get("tasks", []))
        members = _members(session, iteration_id)
        checkpoints = [m.checkpoint_id for m in members if m.checkpoint_id is not None]
        selected = repo.trajectories_of_checkpoints(session, checkpoints)
        by_checkpoint: dict[int, list[int]] = {}
        for t in selected:
            by_checkpoint.setdefault(int(t.checkpoint_id or 0), []).append(t.id)
        batch_ids = [
            b.id
            for purpose in (BatchPurpose.train, BatchPurpose.eval)
            for b in repo.batches_of(session, iteration_id, purpose)
        ]
        shown = repo.pair_trajectory_ids(session, batch_ids)
        wanted = sorted({t.id for t in selected} | set(shown))
        rows = [
            _Row(t.id, t.task, t.policy_id, t.npz_path) for t in repo.trajectories_by_ids(session, wanted)
        ]
    tasks += sorted({m.task for m in members} - set(tasks))
    total = len(rows) + len(tasks)
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    model = load_reward_model(store.path(rm_path))
    joint_pos: dict[int, np.ndarray] = {}
    scores: dict[int, float] = {}
    skipped: list[int] = []
    for row in rows:
        path = store.path(row.npz_path)
        if not path.is_file():
            skipped.append(row.id)
            tick()
            continue
        with np.load(path, allow_pickle=False) as arrays:
            jp = np.asarray(arrays["joint_pos"], dtype=np.float32)
            actions = np.asarray(arrays["actions"], dtype=np.float32)
        joint_pos[row.id] = jp
        scores[row.id] = mean_step_reward(model, jp, actions)
        tick()

    per_policy: dict[int, list[float]] = {}
    for row in rows:
        if row.policy_id is not None and row.id in scores:
            per_policy.setdefault(row.policy_id, []).append(scores[row.id])
    policy_scores = {str(pid): float(np.mean(values)) for pid, values in sorted(per_policy.items())}

    diversity: list[dict[str, Any]] = []
    for task in tasks:
        task_members = [m for m in members if m.task == task]
        states: list[np.ndarray] = []
        labels: list[str] = []
        groups: dict[str, tuple[list[np.ndarray], list[int]]] = {}
        for member in task_members:
            for tid in by_checkpoint.get(member.checkpoint_id or -1, []):
                if tid not in joint_pos:
                    continue
                group = groups.setdefault(member.kind, ([], []))
                group[0].append(joint_pos[tid])
                group[1].append(member.id)
                states.append(joint_pos[tid])
                labels.append(f"{member.kind} seed {member.seed} (#{member.id})")
        png: str | None = None
        if states:
            embedding, point_labels = tsne_embedding(states, labels, seed=0)
            png = tsne_path(iteration_id, task)
            plot_tsne(
                embedding,
                point_labels,
                store.path(png),
                title=f"{task}, iteration {iteration_id}: t-SNE of hand joint positions",
            )
        for kind in KINDS:
            if kind not in groups:
                continue
            trajectories, policy_ids = groups[kind]
            numbers = diversity_report(trajectories, policy_ids)
            diversity.append(
                {
                    "task": task,
                    "kind": kind,
                    "mean_pairwise_distance": _finite(numbers["mean_pairwise_distance"]),
                    "rms_step_distance": _finite(numbers["rms_step_distance"]),
                    "pairs": int(numbers["pairs"]),
                    "align_length": int(numbers["align_length"]),
                    "policies": int(numbers["policies"]),
                    "trajectories": int(numbers["trajectories"]),
                    "tsne_path": png,
                }
            )
        tick()

    evaluation = {
        "reward_model_id": rm_id,
        "trajectory_scores": {str(tid): score for tid, score in sorted(scores.items())},
        "policy_scores": policy_scores,
        "diversity": diversity,
        "skipped_trajectories": skipped,
        "finished_at": utcnow().isoformat(),
    }
    with db.session() as session:
        iteration = repo.by_id(session, iteration_id)
        assert iteration is not None
        # A new dict, so that SQLAlchemy sees the JSON column change.
        iteration.results = {**(iteration.results or {}), "evaluation": evaluation}
        session.commit()
    return evaluation
