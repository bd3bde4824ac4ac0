"""Gold pairs: a trajectory against a copy of itself with joint jitter, whose answer is known.

The copy adds white Gaussian noise to every hand joint at every step (clipped to the joint
limits), so the same motion plays with shaking fingers: any labeler who watches prefers the
original. The finger actions are copied unchanged; gold pairs measure labelers, they are not
reward-model training data.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence

import numpy as np

from server.artifacts import ArtifactStore
from server.db.models import BatchPurpose, Trajectory
from server.db.session import Database
from server.schemas.batches import BatchCreate
from server.services.batches import create_batch
from server.services.trajectories import create_uploaded

DEFAULT_JITTER_RAD = 0.08


def jittered_arrays(
    task: str, arrays: dict[str, np.ndarray], std_rad: float, seed: int
) -> dict[str, np.ndarray]:
    """Copy of a trajectory's arrays with N(0, std_rad) added to each hand joint per step."""
    import sim

    if "qpos" not in arrays:
        raise ValueError("a gold copy needs qpos to re-render")
    env = sim.make(task, num_envs=1, seed=0)
    try:
        hands = env.task
        qpos = np.array(arrays["qpos"], dtype=np.float64)
        rng = np.random.default_rng(seed)
        joints = qpos[:, hands.hand_qadr]  # [H, n_hands, 24]
        noisy = np.clip(joints + rng.normal(0.0, std_rad, joints.shape), hands.hand_lo, hands.hand_hi)
        qpos[:, hands.hand_qadr] = noisy
        out = dict(arrays)
        out["qpos"] = qpos
        out["joint_pos"] = hands.joint_pos(qpos).astype(np.float32)
        return out
    finally:
        env.close()


def make_gold_batch(
    db: Database,
    store: ArtifactStore,
    trajectory_ids: Sequence[int],
    *,
    labels_per_pair: int,
    std_rad: float = DEFAULT_JITTER_RAD,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """One gold pair per source trajectory (original preferred); returns the batch id."""
    from worker.rendering import render_stored_trajectory

    pairs: list[tuple[int, int]] = []
    for index, source_id in enumerate(trajectory_ids):
        with db.session() as session:
            source = session.get(Trajectory, source_id)
            if source is None:
                raise ValueError(f"trajectory {source_id} does not exist")
            task, npz_path = source.task, source.npz_path
        with np.load(store.path(npz_path), allow_pickle=False) as stored:
            arrays = {name: stored[name] for name in stored.files}
        noisy = jittered_arrays(task, arrays, std_rad, seed=source_id)
        buffer = io.BytesIO()
        np.savez(buffer, **noisy)
        with db.session() as session:
            copy = create_uploaded(session, store, task, f"gold-jitter-{std_rad:g}", buffer.getvalue(), None)
        for trajectory_id in (source_id, copy.id):
            render_stored_trajectory(db, store, trajectory_id)
        pairs.append((source_id, copy.id))
        if progress is not None:
            progress(index + 1, len(trajectory_ids))
    body = BatchCreate(
        purpose=BatchPurpose.gold,
        pairs=pairs,
        labels_per_pair=labels_per_pair,
        gold_preferred=[a for a, _ in pairs],
    )
    with db.session() as session:
        return create_batch(session, body, labels_per_pair, None).id
