"""Celery tasks of the ``sim`` queue: thin wrappers that load ids and call plain functions."""

from __future__ import annotations

from server.artifacts import ArtifactStore
from server.config import get_settings
from worker.celery_app import app
from worker.jobs import tracked_job, worker_database
from worker.rendering import render_stored_trajectory


@app.task(name="sim.render_trajectory", acks_late=True)
def render_trajectory(trajectory_id: int, job_id: int | None = None) -> dict[str, object]:
    """Render a stored trajectory's clip; a clip that exists is not rendered again."""
    settings = get_settings()
    db = worker_database(settings)
    try:
        with tracked_job(db, "sim.render_trajectory", trajectory_id, job_id=job_id) as job:
            outcome = render_stored_trajectory(
                db,
                ArtifactStore(settings.artifacts_dir),
                trajectory_id,
                progress=lambda i, n: job.progress(i, n),
            )
        return {
            "trajectory_id": trajectory_id,
            "video_path": outcome.video_path,
            "rendered": outcome.rendered,
        }
    finally:
        db.dispose()


@app.task(name="sim.collect_trajectories", acks_late=True)
def collect_trajectories(
    checkpoint_id: int,
    job_id: int | None = None,
    num_rollouts: int = 5,
    deterministic: bool = True,
    render: bool = True,
) -> dict[str, object]:
    """Roll out a checkpoint ``num_rollouts`` times (mean action, or sampled) and, with
    ``render``, queue the clips for rendering. An iteration passes ``render=False``: rendering is
    its next phase, with a job per clip."""
    from server.jobs import send_now
    from worker.policies import collect_checkpoint

    settings = get_settings()
    db = worker_database(settings)
    try:
        with tracked_job(db, "sim.collect_trajectories", checkpoint_id, job_id=job_id):
            ids = collect_checkpoint(
                db, ArtifactStore(settings.artifacts_dir), checkpoint_id, num_rollouts, deterministic
            )
        if render:
            for trajectory_id in ids:
                send_now(settings, "sim.render_trajectory", trajectory_id)
        return {"checkpoint_id": checkpoint_id, "trajectory_ids": ids}
    finally:
        db.dispose()
