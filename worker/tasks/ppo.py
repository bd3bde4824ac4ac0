"""Celery tasks of the ``train`` queue for PPO."""

from __future__ import annotations

from server.artifacts import ArtifactStore
from server.config import get_settings
from worker.celery_app import app
from worker.jobs import tracked_job, worker_database
from worker.policies import train_policy_row


@app.task(name="ppo.train_policy", acks_late=True)
def train_policy(policy_id: int, job_id: int | None = None) -> dict[str, int]:
    """Train one policy of a set (Alg. 1), resuming from its last checkpoint when run again."""
    settings = get_settings()
    db = worker_database(settings)
    try:
        with tracked_job(db, "ppo.train_policy", policy_id, job_id=job_id) as job:
            iteration = train_policy_row(
                db, ArtifactStore(settings.artifacts_dir), policy_id, progress=job.progress
            )
        return {"policy_id": policy_id, "iteration": iteration}
    finally:
        db.dispose()
