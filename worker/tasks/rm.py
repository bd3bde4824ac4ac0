"""Celery tasks of the ``train`` queue for the reward model: training it, and choosing pairs with it."""

from __future__ import annotations

from server.artifacts import ArtifactStore
from server.config import get_settings
from worker.celery_app import app
from worker.jobs import tracked_job, worker_database
from worker.reward_models import train_reward_model_row


@app.task(name="rm.train", acks_late=True)
def train(reward_model_id: int, job_id: int | None = None) -> dict[str, object]:
    """Train a reward model on all labels so far; resumes from its checkpoint when run again."""
    settings = get_settings()
    db = worker_database(settings)
    try:
        with tracked_job(db, "rm.train", reward_model_id, job_id=job_id) as job:
            return train_reward_model_row(
                db, ArtifactStore(settings.artifacts_dir), reward_model_id, progress=job.progress
            )
    finally:
        db.dispose()


@app.task(name="rm.select_pairs", acks_late=True)
def select_pairs(iteration_id: int, job_id: int | None = None) -> dict[str, object]:
    """Make an iteration's train batch from the candidates an RM scores highest: the parent's, or
    after a warm-up batch the RM of its labels (``worker.pair_selection``)."""
    from worker.pair_selection import select_train_pairs

    settings = get_settings()
    db = worker_database(settings)
    try:
        with tracked_job(db, "rm.select_pairs", iteration_id, job_id=job_id):
            return select_train_pairs(db, ArtifactStore(settings.artifacts_dir), iteration_id)
    finally:
        db.dispose()
