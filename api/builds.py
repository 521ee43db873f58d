"""The heavy part of a request (voxelising an upload, building the targets of a job spec to
validate it) runs in a small pool of processes of the API's own, each limited in address
space and stopped at a time limit, so the API's event loop and threads stay free
(/healthz answers at once) whatever a client sends.

A build that runs past its time limit is interrupted (SIGALRM) or, when it sits in
compiled code that does not return, its process is killed and replaced; one that runs
out of memory gets MemoryError; one whose process dies is refused too. The pool's
processes start from a forkserver that has imported the core once, so a replaced process
is ready within a fraction of a second.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import resource
import signal
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

T = TypeVar("T")

# what every build imports: loaded once in the forkserver, inherited by each process
PRELOAD = ["numpy", "trimesh", "core.spec", "core.workspace", "worker.jobs", "api.warmup"]
GRACE = 2.0  # s between the time limit (SIGALRM) and the kill
START = 120.0  # s a new process may take to start (the first one imports the core)


class BuildRefused(ValueError):
    """A build stopped by a limit (time, memory) or by the death of its process: the
    request is refused with this user-facing message (422)."""


class BuildBusy(Exception):
    """Every build process stayed busy for a whole time limit: retry later (503)."""


class _TimeLimit(BaseException):
    # a BaseException: the build's own `except Exception` blocks do not swallow it
    pass


def _limit_memory(memory_bytes: int) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))


def _alarm(signum: int, frame: Any) -> None:
    raise _TimeLimit


def _call(fn: Callable[..., T], args: tuple[Any, ...], kwargs: dict[str, Any], limit: float) -> T:
    """Runs in a pool process: fn(*args, **kwargs) with SIGALRM after limit seconds."""
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        return fn(*args, **kwargs)
    except _TimeLimit:
        raise TimeoutError from None
    # plain exceptions travel back: a subclass (numpy's MemoryError, pydantic's
    # ValidationError) might not unpickle in the API
    except MemoryError:
        raise MemoryError from None
    except ValueError as exc:
        raise ValueError(str(exc)) from None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _ready() -> int:
    return os.getpid()


class _Slot:
    """One process (a one-worker ProcessPoolExecutor) that can be killed on its own."""

    def __init__(self, context: Any, memory_bytes: int):
        self.context, self.memory_bytes = context, memory_bytes
        self._start()

    def _start(self) -> None:
        self.executor = ProcessPoolExecutor(
            1, mp_context=self.context, initializer=_limit_memory, initargs=(self.memory_bytes,)
        )
        self.pid = self.executor.submit(_ready)  # starts the process now, not at first use

    def replace(self, kill: bool = False) -> None:
        """Start a new process; kill=True first kills the old one, which is alive and busy
        (a dead one's pid may already be someone else's)."""
        if kill:
            try:
                os.kill(self.pid.result(timeout=0), signal.SIGKILL)
            except (ProcessLookupError, TimeoutError, BrokenProcessPool):
                pass
        self.executor.shutdown(wait=False, cancel_futures=True)
        self._start()

    def close(self) -> None:
        self.executor.shutdown(wait=False, cancel_futures=True)


class BuildPool:
    """workers processes; run() blocks the calling thread (never the event loop) until
    its build is done, refused or timed out."""

    def __init__(self, workers: int, time_limit: float, memory_mb: int):
        self.time_limit = time_limit
        self.memory_mb = memory_mb
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(PRELOAD)
        self._free: queue.Queue[_Slot] = queue.Queue()
        self._slots = [_Slot(context, memory_mb * 2**20) for _ in range(workers)]
        for slot in self._slots:
            self._free.put(slot)

    def run(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """fn(*args, **kwargs) in a pool process (fn and its arguments picklable). Raises
        what fn raises, BuildRefused at a limit, BuildBusy when no process came free."""
        try:
            slot = self._free.get(timeout=self.time_limit)
        except queue.Empty:
            raise BuildBusy(
                f"every workspace builder stayed busy for {self.time_limit:g} s; retry later"
            ) from None
        try:
            return self._run(slot, fn, args, kwargs)
        finally:
            self._free.put(slot)

    def _run(self, slot: _Slot, fn: Callable[..., T], args: Any, kwargs: Any) -> T:
        limit = self.time_limit
        too_long = BuildRefused(
            f"building the workspace took longer than the limit of {limit:g} s: use a "
            "coarser pitch, or a smaller or simpler part"
        )
        died = BuildRefused(
            "the workspace builder stopped on this input (its process died): use a "
            "coarser pitch, or a smaller or simpler part"
        )
        try:
            slot.pid.result(timeout=START)  # started (at once but for the first builds)
            future = slot.executor.submit(_call, fn, args, kwargs, limit)
        except (BrokenProcessPool, TimeoutError):  # killed from outside, or did not start
            slot.replace()
            raise died from None
        try:
            return future.result(timeout=limit + GRACE)
        except TimeoutError:  # the build's own (SIGALRM), or it sat in compiled code
            if not future.done():
                slot.replace(kill=True)
            raise too_long from None
        except MemoryError:
            raise BuildRefused(
                f"building the workspace needed more than the limit of {self.memory_mb} MiB "
                "of memory: use a coarser pitch, or a smaller or simpler part"
            ) from None
        except BrokenProcessPool:
            slot.replace()
            raise died from None

    def close(self) -> None:
        for slot in self._slots:
            slot.close()
