"""The Celery app of the workers: queues ``sim`` (rollouts, rendering), ``train`` (PPO, RM) and
``gpu`` (PPO and RM jobs whose config asks for a CUDA device)."""

from __future__ import annotations

import logging
from typing import Any

from celery import Celery, Task
from celery.signals import worker_init, worker_process_init
from kombu import Exchange, Queue

from server.config import get_settings
from server.jobs import QUEUES, queue_for
from worker.jobs import JobNotClaimed

logger = logging.getLogger(__name__)


class SkipsDuplicateMessages(Task):
    """A message whose job already succeeded or runs elsewhere ends as ``{"skipped": reason}``:
    with late acks a broker may redeliver a message the reaper has already sent again."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().__call__(*args, **kwargs)
        except JobNotClaimed as exc:
            logger.info("%s skipped: %s", self.name, exc)
            return {"skipped": str(exc)}


def make_celery() -> Celery:
    settings = get_settings()
    app = Celery(
        "dexprefs",
        broker=settings.broker_url,
        backend=settings.result_backend,
        task_cls=SkipsDuplicateMessages,
    )
    app.conf.update(
        task_queues=tuple(Queue(name, Exchange(name), routing_key=name) for name in QUEUES),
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


@worker_init.connect
@worker_process_init.connect
def limit_torch_threads(**_: Any) -> int:
    """Set torch's intra-op threads to ``settings.torch_threads`` in the worker's main process (the
    solo pool runs tasks there) and in every pool child; returns the number set."""
    import torch

    threads = get_settings().torch_threads
    torch.set_num_threads(threads)
    return threads
