"""The rows two iterations of the loop leave behind, written directly (no worker), and the
labels and requests the evaluation and report tests make on them.

``build_loop`` writes originals, then their rm_finetuned children with parent links, checkpoints
with success rates, ``selected_checkpoints``, trajectories with ready videos and real ``.npz``
files. tests/server/test_reports_evaluate.py, tests/server/test_reports.py and
tests/worker/test_evaluation.py use it.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field

import numpy as np
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.models import (
    BatchPurpose,
    Checkpoint,
    Iteration,
    Label,
    Pair,
    Policy,
    PolicyKind,
    RewardModel,
    Trajectory,
    VideoStatus,
)
from server.repositories import batches as batches_repo

TASKS = ["HandOver", "CatchUnderarm"]
ROLLOUTS = 3
SUCCESS = {
    PolicyKind.original: {("HandOver", 0): 0.6, ("HandOver", 1): 0.8, ("CatchUnderarm", 0): 0.2, ("CatchUnderarm", 1): 0.4},
    PolicyKind.rm_finetuned: {("HandOver", 0): 0.5, ("HandOver", 1): 0.9, ("CatchUnderarm", 0): 0.1, ("CatchUnderarm", 1): None},
}  # fmt: skip
NOT_READY = {("HandOver", 1, 1)}
"""(task, seed, rollout) of the fine-tuned iteration whose video is still pending."""
RM_METRICS = {
    "val_pair_accuracy": 0.75, "val_loss": 0.61, "steps": 40,
    "data": {"labels": 12, "pairs": 10, "windows": 480},
}  # fmt: skip


@dataclass
class Loop:
    it1: int
    it2: int
    rm1: int
    rm2: int
    originals: dict[tuple[str, int], int] = field(default_factory=dict)
    finetuned: dict[tuple[str, int], int] = field(default_factory=dict)
    rollouts: dict[int, list[int]] = field(default_factory=dict)
    """Policy id -> its selected checkpoint's trajectory ids, in rollout order."""
    stale: dict[int, int] = field(default_factory=dict)
    """Policy id -> a trajectory of its unselected checkpoint."""
    train1: int = 0
    train2: int = 0


def _npz(store: ArtifactStore, relative: str, length: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    path = store.path(relative)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        joint_pos=rng.uniform(-1, 1, (length, 2, 24)).astype(np.float32),
        actions=rng.uniform(-1, 1, (length, 2, 20)).astype(np.float32),
    )


def add_iteration(
    session, store, loop: Loop, *, index, parent_id, kind, parents, status="done", phase="done"
):
    """One iteration's policies (two seeds per task), checkpoints and trajectories."""
    config = {"tasks": TASKS, "seeds_per_task": 2, "labels_per_pair": 2, "pairs_per_batch": 4}
    iteration = Iteration(index=index, parent_id=parent_id, status=status, phase=phase, config=config)
    session.add(iteration)
    session.flush()
    selected = {}
    out = {}
    for task in TASKS:
        for seed in (0, 1):
            policy = Policy(
                iteration_id=iteration.id,
                task=task,
                seed=seed,
                kind=kind,
                parent_id=parents.get((task, seed)),
                name=f"{task}-it{index}-s{seed}",
                config={"reward_model_id": loop.rm1} if kind == PolicyKind.rm_finetuned else {},
            )
            session.add(policy)
            session.flush()
            old = Checkpoint(
                policy_id=policy.id, step=2, path=f"p/{policy.id}/2", success_rate=0.0, kept=False
            )
            chosen = Checkpoint(
                policy_id=policy.id,
                step=4,
                path=f"p/{policy.id}/4",
                success_rate=SUCCESS.get(kind, {}).get((task, seed)),
                kept=True,
            )
            session.add_all([old, chosen])
            session.flush()
            selected[str(policy.id)] = {"checkpoint_id": chosen.id, "step": 4, "kept": True}
            ids = []
            for k, checkpoint in [*((k, chosen) for k in range(ROLLOUTS)), (0, old)]:
                relative = f"trajectories/checkpoint-{checkpoint.id}/rollout{k}.npz"
                length = 10 + 3 * k + seed
                _npz(store, relative, length, seed=checkpoint.id * 10 + k)
                ready = (task, seed, k) not in NOT_READY or kind == PolicyKind.original
                trajectory = Trajectory(
                    task=task, policy_id=policy.id, checkpoint_id=checkpoint.id, seed=k, length=length,
                    n_hands=2, npz_path=relative, video_path=f"videos/{checkpoint.id}-{k}.mp4",
                    video_status=VideoStatus.ready if ready else VideoStatus.pending,
                )  # fmt: skip
                session.add(trajectory)
                session.flush()
                ids.append(trajectory.id)
            loop.rollouts[policy.id] = ids[:ROLLOUTS]
            loop.stale[policy.id] = ids[ROLLOUTS]
            out[(task, seed)] = policy.id
    iteration.config = {**config, "selected_checkpoints": selected}
    return iteration.id, out


def build_loop(db, settings, *, phase="done") -> Loop:
    """Iteration 1 (originals, its RM ready) and iteration 2 (rm_finetuned children, fine-tuned
    with RM 1; its own RM ready), each with a train batch. Iteration 1's train batch has HandOver
    pairs only: HandOver is seen, CatchUnderarm unseen."""
    store = ArtifactStore(settings.artifacts_dir)
    loop = Loop(0, 0, 0, 0)
    with db.session() as session:
        loop.it1, loop.originals = add_iteration(
            session, store, loop, index=1, parent_id=None, kind=PolicyKind.original, parents={}
        )
        rm1 = RewardModel(iteration_id=loop.it1, status="ready", path="reward_models/1", metrics=RM_METRICS)
        session.add(rm1)
        session.flush()
        loop.rm1 = rm1.id
        loop.it2, loop.finetuned = add_iteration(
            session, store, loop, index=2, parent_id=loop.it1, kind=PolicyKind.rm_finetuned,
            parents=loop.originals, phase=phase, status="done" if phase == "done" else "running",
        )  # fmt: skip
        rm2 = RewardModel(
            iteration_id=loop.it2,
            parent_id=rm1.id,
            status="ready",
            path="reward_models/2",
            metrics=RM_METRICS,
        )
        session.add(rm2)
        session.flush()
        loop.rm2 = rm2.id
        o0, o1 = (loop.rollouts[loop.originals[("HandOver", s)]] for s in (0, 1))
        train1 = batches_repo.add_with_pairs(
            session, BatchPurpose.train, 1,
            [("HandOver", o0[0], o1[0], None), ("HandOver", o0[1], o1[1], None),
             ("HandOver", o1[2], o0[2], None), ("HandOver", o0[0], o1[1], None)],
            None, loop.it1,
        )  # fmt: skip
        f0, f1 = (loop.rollouts[loop.finetuned[("HandOver", s)]] for s in (0, 1))
        train2 = batches_repo.add_with_pairs(
            session, BatchPurpose.train, 1, [("HandOver", f0[1], f1[0], None)], None, loop.it2
        )
        loop.train1, loop.train2 = train1.id, train2.id
        session.commit()
    return loop


def pairs_of(db, batch_id) -> list[tuple[str, int, int]]:
    with db.session() as session:
        rows = session.scalars(select(Pair).where(Pair.batch_id == batch_id).order_by(Pair.id))
        return [(p.task, p.trajectory_a_id, p.trajectory_b_id) for p in rows]


def add_label(db, labeler_id, batch_id, a, b, preferred, *, shown_left, repeat_of=None, gold=None):
    """A label on the pair (a, b) of the batch; ``preferred`` a trajectory id or None (Not Sure),
    ``shown_left`` the trajectory that was on the left, so the choice follows from the two."""
    with db.session() as session:
        pair = session.scalars(
            select(Pair).where(
                Pair.batch_id == batch_id, Pair.trajectory_a_id == a, Pair.trajectory_b_id == b,
                Pair.repeat_of_id.is_(None), Pair.gold_preferred_id.is_(None),
            )
        ).first()  # fmt: skip
        if repeat_of is not None or gold is not None or pair is None:
            pair = Pair(
                batch_id=batch_id, task="HandOver" if pair is None else pair.task, trajectory_a_id=a,
                trajectory_b_id=b, labels_wanted=1, labels_missing=1, repeat_of_id=repeat_of,
                repeat_for_id=labeler_id if repeat_of else None, gold_preferred_id=gold,
            )  # fmt: skip
            session.add(pair)
            session.flush()
        choice = "not_sure" if preferred is None else ("left" if preferred == shown_left else "right")
        session.add(
            Label(
                pair_id=pair.id, labeler_id=labeler_id, choice=choice, left_trajectory_id=shown_left,
                preferred_trajectory_id=preferred, client_token=uuid.uuid4().hex,
            )
        )  # fmt: skip
        pair.labels_missing -= 1
        session.commit()
        return pair.id


def label_the_loop(db, loop: Loop, eval_batch_id: int, labeler_id: int) -> None:
    """Hand-counted labels (see the expected numbers in the tests below)."""
    o = {key: loop.rollouts[pid] for key, pid in loop.originals.items()}
    f = {key: loop.rollouts[pid] for key, pid in loop.finetuned.items()}
    h0, h1, c0, c1 = ("HandOver", 0), ("HandOver", 1), ("CatchUnderarm", 0), ("CatchUnderarm", 1)
    # iteration 1's train batch: O(H,0) wins 2, loses 1, one Not Sure
    add_label(db, labeler_id, loop.train1, o[h0][0], o[h1][0], o[h0][0], shown_left=o[h1][0])
    add_label(db, labeler_id, loop.train1, o[h0][1], o[h1][1], o[h1][1], shown_left=o[h1][1])
    add_label(db, labeler_id, loop.train1, o[h1][2], o[h0][2], o[h0][2], shown_left=o[h1][2])
    add_label(db, labeler_id, loop.train1, o[h0][0], o[h1][1], None, shown_left=o[h0][0])
    # iteration 2's train batch: F(H,1) beats F(H,0)
    add_label(db, labeler_id, loop.train2, f[h0][1], f[h1][0], f[h1][0], shown_left=f[h0][1])
    # eval batch (a = fine-tuned, b = original)
    e1 = add_label(db, labeler_id, eval_batch_id, f[h0][0], o[h0][0], f[h0][0], shown_left=f[h0][0])
    # the fine-tuned trajectory shown on the right and chosen: "right" counts for Policy+RM
    add_label(db, labeler_id, eval_batch_id, f[h1][0], o[h1][0], f[h1][0], shown_left=o[h1][0])
    add_label(db, labeler_id, eval_batch_id, f[h0][1], o[h0][1], o[h0][1], shown_left=o[h0][1])
    add_label(db, labeler_id, eval_batch_id, f[h0][2], o[h0][2], None, shown_left=o[h0][2])
    add_label(db, labeler_id, eval_batch_id, f[c0][0], o[c0][0], o[c0][0], shown_left=f[c0][0])
    add_label(db, labeler_id, eval_batch_id, f[c1][0], o[c1][0], None, shown_left=f[c1][0])
    # excluded everywhere: a repeat (sides swapped) answered the other way, and a gold pair
    add_label(db, labeler_id, eval_batch_id, f[h0][0], o[h0][0], o[h0][0], shown_left=o[h0][0], repeat_of=e1)
    add_label(db, labeler_id, eval_batch_id, f[h0][0], o[h0][1], o[h0][1], shown_left=f[h0][0], gold=o[h0][1])


def post_evaluate(client, admin, iteration_id, body=None):
    return client.post(f"/api/v1/iterations/{iteration_id}/evaluate", headers=admin.headers, json=body)
