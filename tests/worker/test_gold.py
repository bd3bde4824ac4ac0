from __future__ import annotations

import io

import numpy as np
import pytest
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.models import Batch, BatchPurpose, Pair, Trajectory, VideoStatus
from server.services.trajectories import create_uploaded
from worker.gold import jittered_arrays, make_gold_batch


def _jerk(joint_pos: np.ndarray) -> float:
    return float(np.abs(np.diff(joint_pos, n=3, axis=0)).mean())


def test_jitter_shakes_the_joints_within_limits_and_keeps_the_rest():
    import sim

    arrays = sim.rollout.scripted_rollout("HandOver", seed=3, max_steps=30)
    noisy = jittered_arrays("HandOver", arrays, std_rad=0.08, seed=1)
    assert noisy["qpos"].shape == arrays["qpos"].shape
    assert _jerk(noisy["joint_pos"]) > 3 * _jerk(arrays["joint_pos"])
    assert np.all(np.abs(noisy["joint_pos"]) <= 1.0)
    np.testing.assert_array_equal(noisy["actions"], arrays["actions"])
    env = sim.make("HandOver", num_envs=1)
    untouched = np.setdiff1d(np.arange(arrays["qpos"].shape[1]), env.task.hand_qadr.ravel())
    env.close()
    np.testing.assert_array_equal(noisy["qpos"][:, untouched], arrays["qpos"][:, untouched])


@pytest.mark.slow
def test_gold_batch_pairs_each_source_with_its_jittered_copy(db, settings):
    import sim

    store = ArtifactStore(settings.artifacts_dir)
    buffer = io.BytesIO()
    np.savez(buffer, **sim.rollout.scripted_rollout("HandOver", seed=2, max_steps=10))
    with db.session() as session:
        source = create_uploaded(session, store, "HandOver", "scripted", buffer.getvalue(), None).id
    batch_id = make_gold_batch(db, store, [source], labels_per_pair=2)
    with db.session() as session:
        batch = session.get(Batch, batch_id)
        pair = session.scalars(select(Pair).where(Pair.batch_id == batch_id)).one()
        copy = session.get(Trajectory, pair.trajectory_b_id)
        assert batch.purpose == BatchPurpose.gold and pair.labels_wanted == 2
        assert (pair.trajectory_a_id, pair.gold_preferred_id) == (source, source)
        assert (
            copy.video_status == VideoStatus.ready
            and session.get(Trajectory, source).video_status == VideoStatus.ready
        )
