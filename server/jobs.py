"""Enqueue Celery tasks by name, only after the transaction that asked for them commits.

The API process never imports the worker: it sends a task name and ids. A rolled-back request
sends nothing. A send that fails after the commit (broker down, a result backend it cannot open)
is logged and left to the worker's periodic tick, which advances every unfinished iteration and
re-sends jobs still queued after ``queued_job_seconds``: the request that committed answers with
its stored row instead of a 500 that would make a client retry and store a second one.
"""

from __future__ import annotations

import logging
from functools import lru_cache
from typing import Any

from celery import Celery
from sqlalchemy import event
from sqlalchemy.orm import Session

from server.config import Settings

log = logging.getLogger(__name__)

QUEUE_OF = {"sim": "sim", "ppo": "train", "rm": "train", "iteration": "sim", "system": "sim"}
"""Task-name prefix -> queue: simulation and rendering on ``sim``, training on ``train``."""
GPU_QUEUE = "gpu"
"""The queue of the training jobs whose config asks for a CUDA device (``worker.iteration_jobs.job_queue``):
only a worker started with ``--queues gpu`` takes them."""
QUEUES = ("sim", "train", GPU_QUEUE)


@lru_cache
def celery_client(broker_url: str, result_backend: str) -> Celery:
    return Celery("dexprefs-api", broker=broker_url, backend=result_backend)


def queue_for(task_name: str) -> str:
    return QUEUE_OF.get(task_name.split(".", 1)[0], "sim")


def send_now(settings: Settings, task_name: str, *args: Any, queue: str | None = None) -> Any:
    """Send ``task_name(*args)`` to ``queue``, by default the task name's (:func:`queue_for`);
    returns Celery's ``AsyncResult`` (the loop itself never waits on one)."""
    queue = queue or queue_for(task_name)
    if queue not in QUEUES:
        raise ValueError(f"unknown queue {queue!r}; known: {', '.join(QUEUES)}")
    return celery_client(settings.broker_url, settings.result_backend).send_task(
        task_name, args=list(args), queue=queue, routing_key=queue
    )


def enqueue_after_commit(session: Session, settings: Settings, task_name: str, *args: Any) -> None:
    def _send(_session: Session) -> None:
        try:
            send_now(settings, task_name, *args)
        except Exception:  # noqa: BLE001  (committed already: the periodic tick sends it later)
            log.warning(
                "could not send %s%r after commit; the worker's tick will", task_name, args, exc_info=True
            )

    event.listen(session, "after_commit", _send, once=True)
