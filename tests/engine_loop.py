"""The event-driven loop driven by hand: a dispatcher whose messages a test delivers, in a
shuffled order and each twice if asked (what Celery may do after redeliveries)."""

from worker import engine
from worker.settings import Settings

SETTINGS = Settings(max_attempts=3, dispatch_slack=2)
ALIVE = {"worker": "w@test", "instance": "i-alive", "pid": 1}


class QueueDispatch:
    def __init__(self):
        self.queue: list[tuple] = []

    def send(self, messages):
        self.queue += [("msg", *m) for m in messages]

    def start(self, jid):
        self.queue.append(("start", jid))


def deliver(store, d, task, settings=SETTINGS):
    if task[0] == "start":
        engine.start(store, task[1], d, settings)
    else:
        engine.run_message(store, *task[1:], d, ALIVE, settings)


def drain(store, d, rng, duplicate=True, settings=SETTINGS):
    while d.queue:
        rng.shuffle(d.queue)
        task = d.queue.pop()
        deliver(store, d, task, settings)
        if duplicate:
            deliver(store, d, task, settings)
