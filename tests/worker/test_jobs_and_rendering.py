from __future__ import annotations

import io

import numpy as np
import pytest
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.models import Job, JobStatus, Trajectory, VideoStatus
from server.services.trajectories import create_uploaded
from worker.jobs import tracked_job


def test_tracked_job_records_progress_success_and_failure(db):
    with tracked_job(db, "test.work", 7) as job:
        job.progress(3, 10, "three of ten")
        job.progress(10, 10)
    with pytest.raises(RuntimeError, match="boom"), tracked_job(db, "test.work", 8):
        raise RuntimeError("boom")
    with db.session() as session:
        ok, failed = session.scalars(select(Job).order_by(Job.id)).all()
    assert (ok.status, ok.current, ok.total, ok.attempts) == (JobStatus.succeeded, 10, 10, 1)
    assert ok.started_at <= ok.finished_at and ok.heartbeat_at is not None
    assert failed.status == JobStatus.failed and failed.error.startswith("RuntimeError: boom")


def test_a_rerun_claims_the_same_unfinished_job_row(db):
    with db.session() as session:
        session.add(Job(kind="test.work", target_id=5, status=JobStatus.running, attempts=1))
        session.commit()
    with tracked_job(db, "test.work", 5):
        pass
    with db.session() as session:
        jobs = session.scalars(select(Job)).all()
    assert len(jobs) == 1 and jobs[0].attempts == 2 and jobs[0].status == JobStatus.succeeded


@pytest.mark.slow
def test_render_stored_trajectory_replays_qpos_once(db, settings):
    import sim
    from sim.video import probe_clip
    from worker.rendering import render_stored_trajectory

    arrays = sim.rollout.scripted_rollout("HandOver", seed=1, max_steps=12)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    store = ArtifactStore(settings.artifacts_dir)
    with db.session() as session:
        trajectory = create_uploaded(session, store, "HandOver", "scripted", buffer.getvalue(), None)
    assert trajectory.video_status == VideoStatus.none

    steps: list[tuple[int, int]] = []
    first = render_stored_trajectory(db, store, trajectory.id, progress=lambda i, n: steps.append((i, n)))
    assert first.rendered and steps[-1] == (len(arrays["qpos"]), len(arrays["qpos"]))
    clip = probe_clip(store.path(first.video_path))
    assert clip["codec"] == "h264" and clip["frames"] == len(arrays["qpos"])
    with db.session() as session:
        row = session.get(Trajectory, trajectory.id)
        assert row.video_status == VideoStatus.ready and row.video_path == first.video_path
        assert row.poster_path and store.exists(row.poster_path)
    second = render_stored_trajectory(db, store, trajectory.id)
    assert not second.rendered and second.video_path == first.video_path


def test_render_without_qpos_fails_clearly_and_marks_the_row(db, settings):
    from tests.conftest import npz_bytes
    from worker.rendering import NothingToRender, render_stored_trajectory

    store = ArtifactStore(settings.artifacts_dir)
    with db.session() as session:
        trajectory = create_uploaded(session, store, "HandOver", None, npz_bytes(), None)
    with pytest.raises(NothingToRender, match="no qpos"):
        render_stored_trajectory(db, store, trajectory.id)
    with db.session() as session:
        assert session.get(Trajectory, trajectory.id).video_status == VideoStatus.failed
