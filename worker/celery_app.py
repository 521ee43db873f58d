"""The Celery application: Redis broker, late acks, one task at a time per process."""

from __future__ import annotations

import logging
from typing import Any

from celery import Celery
from celery.signals import setup_logging

from worker import logs
from worker.settings import get_settings

settings = get_settings()

app = Celery("crdesign", broker=settings.redis_url, include=["worker.tasks"])
app.conf.update(
    # a task is acknowledged after it ran; a worker that dies takes nothing with it
    task_acks_late=True,
    task_reject_on_worker_lost=True,
    worker_prefetch_multiplier=1,
    broker_transport_options={"visibility_timeout": settings.visibility_timeout},
    broker_connection_retry_on_startup=True,
    broker_connection_max_retries=None,
    # a full Redis (OutOfMemoryError, a ResponseError: a channel error to kombu) stops the
    # consumer like a lost connection, which reconnects with backoff, instead of ending
    # the worker with "Unrecoverable error"
    broker_channel_error_retry=True,
    task_ignore_result=True,  # results live in the job store, not in a result backend
    # the soft limit raises in the task (a failed attempt of its message); a message still
    # running at the hard limit is killed and put back in the queue, as if its worker died
    task_soft_time_limit=settings.eval_time_limit,
    task_time_limit=settings.hard_time_limit,
    task_acks_on_timeout=False,
    task_default_queue="crdesign",
    worker_hijack_root_logger=False,
    worker_send_task_events=False,
)


@setup_logging.connect
def _logs(loglevel: Any = None, **_: Any) -> None:
    """The workers log in the service's format (CRDESIGN_LOG_FORMAT), Celery's own lines
    included: a receiver of this signal replaces Celery's logging set-up."""
    level = logging.getLevelName(loglevel) if isinstance(loglevel, int) else loglevel
    logs.setup(settings.json_logs, str(level or "INFO"))
