"""The Celery app of the workers: queues ``sim`` (rollouts, rendering) and ``train`` (PPO, RM)."""

from __future__ import annotations

from celery import Celery
from kombu import Exchange, Queue

from server.config import get_settings
from server.jobs import queue_for


def make_celery() -> Celery:
    settings = get_settings()
    app = Celery("dexprefs", broker=settings.broker_url, backend=settings.result_backend)
    app.conf.update(
        task_queues=tuple(Queue(name, Exchange(name), routing_key=name) for name in ("sim", "train")),
        task_default_queue="sim",
        task_routes=(lambda name, args, kwargs, options, task=None, **kw: {"queue": queue_for(name)},),
        # Tasks take ids and are idempotent, so a message may be acknowledged only after the work.
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        broker_connection_retry_on_startup=True,
        task_track_started=True,
        imports=(
            "worker.tasks.system",
            "worker.tasks.sim",
            "worker.tasks.ppo",
            "worker.tasks.rm",
            "worker.tasks.iteration",
            "worker.tasks.evaluation",
        ),
    )
    return app


app = make_celery()
