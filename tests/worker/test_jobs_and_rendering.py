from __future__ import annotations

import io
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import Checkpoint, Job, JobStatus, Policy, Trajectory, VideoStatus
from server.services.trajectories import create_uploaded
from worker.jobs import LIVE_HEARTBEAT_SECONDS, JobNotClaimed, tracked_job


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


def _job(db, status, heartbeat_age_s=None, attempts=1):
    with db.session() as session:
        job = Job(kind="test.work", target_id=9, status=status, attempts=attempts)
        if heartbeat_age_s is not None:
            job.heartbeat_at = utcnow() - timedelta(seconds=heartbeat_age_s)
        session.add(job)
        session.commit()
        return job.id


def _attempts(db, job_id):
    with db.session() as session:
        job = session.get(Job, job_id)
        return job.status, job.attempts


def test_a_duplicate_message_does_not_run_a_done_or_live_job_again(db):
    done = _job(db, JobStatus.succeeded)
    with (
        pytest.raises(JobNotClaimed, match="already succeeded"),
        tracked_job(db, "test.work", 9, job_id=done),
    ):
        pytest.fail("the body of a succeeded job ran again")
    assert _attempts(db, done) == (JobStatus.succeeded, 1)

    live = _job(db, JobStatus.running, heartbeat_age_s=1)
    with pytest.raises(JobNotClaimed, match="live worker"), tracked_job(db, "test.work", 9, job_id=live):
        pytest.fail("a job with a live heartbeat ran twice at once")
    assert _attempts(db, live) == (JobStatus.running, 1)

    # Its worker died: the heartbeat is older than the live window, so the next message claims it.
    with db.session() as session:
        session.get(Job, live).heartbeat_at = utcnow() - timedelta(seconds=LIVE_HEARTBEAT_SECONDS + 1)
        session.commit()
    with tracked_job(db, "test.work", 9, job_id=live):
        pass
    assert _attempts(db, live) == (JobStatus.succeeded, 2)


def test_the_celery_task_skips_a_duplicate_message(db, settings_env):
    from worker.tasks.sim import render_trajectory

    done = _job(db, JobStatus.succeeded)
    result = render_trajectory(12345, done)  # no such trajectory: any work would raise
    assert result == {"skipped": f"job {done} (test.work 9) already succeeded; nothing to do"}
    assert _attempts(db, done) == (JobStatus.succeeded, 1)


def test_collect_trajectories_queues_renders_unless_an_iteration_asks_it_not_to(
    db, settings_env, monkeypatch
):
    """The issue's sim.collect_trajectories(checkpoint_id) queues the clips for rendering; an
    iteration sends render=False, because rendering is its next phase with a job per clip."""
    from worker.tasks import sim as sim_tasks

    with db.session() as session:
        policy = Policy(task="HandOver", seed=1)
        session.add(policy)
        session.flush()
        checkpoint = Checkpoint(policy_id=policy.id, step=10, path="checkpoints/p/10", kept=True)
        session.add(checkpoint)
        session.flush()
        for _ in range(2):  # collected before: the task returns them instead of rolling out again
            session.add(
                Trajectory(
                    task="HandOver", length=12, n_hands=2, npz_path="x.npz", checkpoint_id=checkpoint.id
                )
            )
        session.commit()
        checkpoint_id = checkpoint.id
        trajectory_ids = sorted(session.scalars(select(Trajectory.id)).all())
    sent: list[tuple[str, tuple]] = []
    monkeypatch.setattr("server.jobs.send_now", lambda _settings, name, *args: sent.append((name, args)))

    result = sim_tasks.collect_trajectories(checkpoint_id)
    assert result == {"checkpoint_id": checkpoint_id, "trajectory_ids": trajectory_ids}
    assert sent == [("sim.render_trajectory", (i,)) for i in trajectory_ids]

    sent.clear()
    again = sim_tasks.collect_trajectories(checkpoint_id, None, 5, False, False)
    assert again["trajectory_ids"] == trajectory_ids and sent == []


@pytest.mark.slow
def test_render_stored_trajectory_replays_qpos_once(db, settings):
    import sim
    from sim.encoding import probe_clip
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
