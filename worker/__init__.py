"""crdesign's Celery workers: the Redis job store and the event-driven generation loop."""
