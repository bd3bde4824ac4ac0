"""Rows of an evaluated iteration for the dashboard tests, written directly (no worker).

``build_evaluated_iteration`` writes two iterations: the first done (originals, a labelled train
batch, a ready RM), the second labeling (fine-tuned children, an answered eval batch, an analysed
evaluation with diversity and a t-SNE PNG). tests/server/test_report_plots.py,
tests/server/test_report_pages.py and tests/browser/test_admin_iteration_page.py read it.
"""

from __future__ import annotations

import struct
import uuid
from dataclasses import dataclass, field
from datetime import timedelta

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import (
    Batch,
    BatchPurpose,
    Checkpoint,
    Choice,
    Iteration,
    Job,
    JobStatus,
    Label,
    Pair,
    Policy,
    PolicyKind,
    RewardModel,
    Role,
    TrainingMetric,
    Trajectory,
    VideoStatus,
)
from server.services.users import create_user

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TASKS = ("HandOver", "DoorOpen")
# Eval answers per task, one label per (fine-tuned, original) pair: "f" prefers the fine-tuned
# trajectory, "o" the original, "n" Not Sure. Hand-counted shares are in the tests.
EVAL_ANSWERS = {"HandOver": "ffof", "DoorOpen": "foon"}
SUCCESS = {  # task -> (original seeds, fine-tuned seeds)
    "HandOver": ((0.4, 0.6), (0.7, 0.9)),
    "DoorOpen": ((0.2, 0.4), (0.3, 0.5)),
}


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG_SIGNATURE
    return struct.unpack(">II", data[16:24])


@dataclass
class Built:
    parent_id: int
    iteration_id: int
    labeler_ids: list[int]
    eval_batch_id: int = 0
    train_pair_ids: list[int] = field(default_factory=list)
    originals: list[int] = field(default_factory=list)
    finetuned: list[int] = field(default_factory=list)


def label_pair(session, pair: Pair, labeler_id: int, preferred: int | None, at) -> None:
    session.add(
        Label(
            pair_id=pair.id,
            labeler_id=labeler_id,
            choice=Choice.not_sure
            if preferred is None
            else Choice.left
            if preferred == pair.trajectory_a_id
            else Choice.right,
            left_trajectory_id=pair.trajectory_a_id,
            preferred_trajectory_id=preferred,
            watch_ms=4000,
            client_token=uuid.uuid4().hex,
            created_at=at,
        )
    )
    pair.labels_missing -= 1


def add_pair(session, batch: Batch, task: str, a: int, b: int, wanted: int = 1) -> Pair:
    pair = Pair(
        batch_id=batch.id,
        task=task,
        trajectory_a_id=a,
        trajectory_b_id=b,
        labels_wanted=wanted,
        labels_missing=wanted,
    )
    session.add(pair)
    session.flush()
    return pair


def add_policy_with_rollouts(session, iteration, task, seed, kind, success, parent=None, rm_id=None, steps=5):
    policy = Policy(
        iteration_id=iteration.id,
        task=task,
        seed=seed,
        kind=kind,
        parent_id=parent,
        config={"reward_model_id": rm_id} if rm_id else {},
    )
    session.add(policy)
    session.flush()
    checkpoint = Checkpoint(
        policy_id=policy.id, step=steps, path=f"runs/{policy.id}/ckpt", success_rate=success, kept=True
    )
    session.add(checkpoint)
    session.flush()
    trajectories = [
        Trajectory(
            task=task, policy_id=policy.id, checkpoint_id=checkpoint.id, seed=k, length=40, n_hands=2,
            npz_path=f"trajectories/{policy.id}-{k}.npz", video_path=f"videos/{policy.id}-{k}.mp4",
            video_status=VideoStatus.ready,
        )
        for k in range(2)
    ]  # fmt: skip
    session.add_all(trajectories)
    for step in range(1, steps + 1):
        values = {"task_reward": 0.1 * step + 0.02 * seed, "success_rate": min(1.0, success * step / steps)}
        if kind == PolicyKind.rm_finetuned:
            values["r_hf"] = 0.2 + 0.05 * step - 0.01 * seed
        session.add(TrainingMetric(policy_id=policy.id, step=step, values=values))
    session.flush()
    return policy, [t.id for t in trajectories]


def write_tsne_png(store: ArtifactStore, relative: str, policy_labels: list[str]) -> None:
    """A t-SNE-like PNG drawn by the worker's own plot function: a cluster of points per policy."""
    import numpy as np

    from worker.reports.diversity import plot_tsne

    rng = np.random.default_rng(0)
    centres = rng.normal(0, 8, (len(policy_labels), 2))
    embedding = np.concatenate([c + rng.normal(0, 1.5, (60, 2)) for c in centres])
    labels = [label for label in policy_labels for _ in range(60)]
    plot_tsne(embedding, labels, store.path(relative), title="t-SNE of HandOver joint positions")


def build_evaluated_iteration(db, store: ArtifactStore, now=None) -> Built:
    """Iteration 1 (done: originals, a labelled train batch of HandOver only, a ready RM) and
    iteration 2 (running, labeling: fine-tuned children, 2 of 4 train labels in, an eval batch
    with the labels of ``EVAL_ANSWERS``, an analysed evaluation with diversity and a t-SNE PNG)."""
    now = now or utcnow()
    with db.session() as session:
        labelers = [
            create_user(session, f"{name}-{uuid.uuid4().hex[:4]}", "password-123", Role.labeler)
            for name in ("ana", "bo")
        ]
        labeler_ids = [u.id for u in labelers]
        config1 = {
            "tasks": list(TASKS),
            "seeds_per_task": 2,
            "rollouts_per_checkpoint": 2,
            "pairs_per_batch": 1,
            "labels_per_pair": 1,
        }
        first = Iteration(index=1, status="done", phase="done", config=config1)
        session.add(first)
        session.flush()
        originals: dict[tuple[str, int], tuple[Policy, list[int]]] = {}
        for task in TASKS:
            for seed in range(2):
                originals[(task, seed)] = add_policy_with_rollouts(
                    session, first, task, seed, PolicyKind.original, SUCCESS[task][0][seed]
                )
        train1 = Batch(iteration_id=first.id, purpose=BatchPurpose.train, size=1, labels_per_pair=1)
        session.add(train1)
        session.flush()
        a, b = originals[("HandOver", 0)][1][0], originals[("HandOver", 1)][1][0]
        label_pair(
            session, add_pair(session, train1, "HandOver", a, b), labeler_ids[0], a, now - timedelta(days=1)
        )
        rm = RewardModel(
            iteration_id=first.id, status="ready", path="reward_models/1",
            metrics={"val_pair_accuracy": 0.75, "val_window_accuracy": 0.7, "val_loss": 0.52, "data": {"labels": 1, "pairs": 1, "windows": 33}},
        )  # fmt: skip
        session.add(rm)
        session.flush()

        config2 = config1 | {"pairs_per_batch": 2, "labels_per_pair": 2}
        second = Iteration(index=2, parent_id=first.id, status="running", phase="labeling", config=config2)
        session.add(second)
        session.flush()
        built = Built(parent_id=first.id, iteration_id=second.id, labeler_ids=labeler_ids)
        eval_batch = Batch(iteration_id=second.id, purpose=BatchPurpose.eval, size=8, labels_per_pair=1)
        train2 = Batch(iteration_id=second.id, purpose=BatchPurpose.train, size=2, labels_per_pair=2)
        session.add_all([eval_batch, train2])
        session.flush()
        built.eval_batch_id = eval_batch.id
        children: dict[tuple[str, int], tuple[Policy, list[int]]] = {}
        for task in TASKS:
            answers = iter(EVAL_ANSWERS[task])
            for seed in range(2):
                parent, theirs = originals[(task, seed)]
                child, mine = add_policy_with_rollouts(
                    session, second, task, seed, PolicyKind.rm_finetuned, SUCCESS[task][1][seed],
                    parent=parent.id, rm_id=rm.id, steps=3,
                )  # fmt: skip
                children[(task, seed)] = (child, mine)
                built.originals.append(parent.id)
                built.finetuned.append(child.id)
                for k in range(2):
                    pair = add_pair(session, eval_batch, task, mine[k], theirs[k])
                    answer = next(answers)
                    preferred = {"f": mine[k], "o": theirs[k], "n": None}[answer]
                    label_pair(
                        session,
                        pair,
                        labeler_ids[(seed + k) % 2],
                        preferred,
                        now - timedelta(minutes=30 - 5 * k - seed),
                    )
        hand = [children[("HandOver", s)][1] for s in range(2)]
        pairs = [add_pair(session, train2, "HandOver", hand[0][k], hand[1][k], wanted=2) for k in range(2)]
        built.train_pair_ids = [p.id for p in pairs]
        label_pair(session, pairs[0], labeler_ids[0], hand[0][0], now - timedelta(minutes=20))
        label_pair(session, pairs[0], labeler_ids[1], hand[1][0], now - timedelta(minutes=19))

        ok = JobStatus.succeeded
        for policy, _ in children.values():
            session.add(
                Job(
                    kind="ppo.train_policy",
                    target_id=policy.id,
                    iteration_id=second.id,
                    status=ok,
                    attempts=1,
                )
            )
            session.add(
                Job(
                    kind="sim.collect_trajectories",
                    target_id=policy.id,
                    iteration_id=second.id,
                    status=ok,
                    attempts=1,
                )
            )
        for _, mine in children.values():
            for trajectory_id in mine:
                session.add(
                    Job(
                        kind="sim.render_trajectory",
                        target_id=trajectory_id,
                        iteration_id=second.id,
                        status=ok,
                        attempts=1,
                    )
                )
        session.add(
            Job(kind="iteration.evaluate", target_id=second.id, iteration_id=second.id, status=ok, attempts=2,
                message="scored 16 trajectories")
        )  # fmt: skip

        for policy, theirs in originals.values():
            session.add(
                Job(
                    kind="ppo.train_policy", target_id=policy.id, iteration_id=first.id, status=ok, attempts=1
                )
            )
            session.add(
                Job(
                    kind="sim.collect_trajectories",
                    target_id=policy.id,
                    iteration_id=first.id,
                    status=ok,
                    attempts=1,
                )
            )
            for trajectory_id in theirs:
                session.add(
                    Job(
                        kind="sim.render_trajectory",
                        target_id=trajectory_id,
                        iteration_id=first.id,
                        status=ok,
                        attempts=1,
                    )
                )
        session.add(Job(kind="rm.train", target_id=rm.id, iteration_id=first.id, status=ok, attempts=1))

        tsne_path = f"reports/iteration-{second.id}/tsne-HandOver.png"
        hand_policies = [
            f"{p.kind.value} seed {p.seed} (#{p.id})"
            for p, _ in (
                *(originals[("HandOver", s)] for s in range(2)),
                *(children[("HandOver", s)] for s in range(2)),
            )
        ]
        write_tsne_png(store, tsne_path, hand_policies)
        scores = {str(p.id): 0.1 + 0.02 * i for i, (p, _) in enumerate(originals.values())}
        scores |= {str(p.id): 0.4 + 0.03 * i for i, (p, _) in enumerate(children.values())}
        second.results = {
            "evaluation": {
                "reward_model_id": rm.id,
                "finished_at": now.isoformat(),
                "policy_scores": scores,
                "diversity": [
                    {"task": "HandOver", "kind": "original", "mean_pairwise_distance": 3.25, "policies": 2, "trajectories": 4, "tsne_path": tsne_path},
                    {"task": "HandOver", "kind": "rm_finetuned", "mean_pairwise_distance": 2.5, "policies": 2, "trajectories": 4, "tsne_path": tsne_path},
                    {"task": "DoorOpen", "kind": "original", "mean_pairwise_distance": 4.0, "policies": 2, "trajectories": 4, "tsne_path": None},
                ],
            }
        }  # fmt: skip
        session.commit()
    return built
