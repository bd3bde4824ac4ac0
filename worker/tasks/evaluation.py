"""Celery task of an evaluated iteration's analysis (queue ``sim``): RM scores, diversity, t-SNE.

Sent by ``POST /api/v1/iterations/{id}/evaluate`` after its job row commits; the reaper may send
it again (``worker.iteration_jobs.RESENDABLE``), so it is ``task(target_id, job_id)`` and idempotent.
"""

from __future__ import annotations

from server.artifacts import ArtifactStore
from server.config import get_settings
from worker.celery_app import app
from worker.evaluation import EVALUATE, evaluate_iteration
from worker.jobs import tracked_job, worker_database


@app.task(name=EVALUATE, acks_late=True)
def evaluate(iteration_id: int, job_id: int | None = None) -> dict[str, object]:
    """Score the iteration's trajectories with its RM, measure diversity, draw t-SNE; store them."""
    settings = get_settings()
    db = worker_database(settings)
    try:
        with tracked_job(db, EVALUATE, iteration_id, job_id=job_id, iteration_id=iteration_id) as job:
            job.phase("analysis")
            evaluation = evaluate_iteration(
                db, ArtifactStore(settings.artifacts_dir), iteration_id, progress=job.progress
            )
        return {
            "iteration_id": iteration_id,
            "reward_model_id": evaluation["reward_model_id"],
            "trajectories": len(evaluation["trajectory_scores"]),
        }
    finally:
        db.dispose()
