"""The heavy part of a request (voxelising an upload, building the targets of a job spec to
validate it) runs in a small pool of processes of the API's own, each limited in address
space and stopped at a time limit, so the API's event loop and threads stay free
(/healthz answers at once) whatever a client sends.

A request waits for its build on the event loop (holding no thread), in a queue of bounded
length where the owners take turns: one owner runs at most `running_per_owner` builds at
once (fewer than the processes, so one owner always leaves one to the others) and holds
at most `per_owner` running or waiting ones; beyond that it is refused at once
(BuildQuota, 429), and when the whole queue is full so is everyone (BuildBusy, 503).

A build that runs past its time limit is interrupted (SIGALRM) or, when it sits in
compiled code that does not return, its process is killed and replaced; one that runs
out of memory gets MemoryError; one whose process dies is refused too. The pool's
processes start from a forkserver that has imported the core once, so a replaced process
is ready within a fraction of a second.
"""

from __future__ import annotations

import asyncio
import math
import multiprocessing
import os
import resource
import signal
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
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
    """The queue of builds is full: retry later (503)."""

    def __init__(self, message: str, retry_after: int):
        super().__init__(message)
        self.retry_after = retry_after


class BuildQuota(BuildBusy):
    """The owner has as many builds running or waiting as allowed: retry later (429)."""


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


def _shielded(future: Future[T]) -> asyncio.Future[T]:
    """A process's future to await with a timeout: the timeout does not cancel it (the
    build is killed instead), and its outcome, once nobody waits for it, is dropped."""
    wrapped = asyncio.wrap_future(future)
    wrapped.add_done_callback(lambda f: f.cancelled() or f.exception())
    return asyncio.shield(wrapped)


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
    """workers processes; run() waits on the event loop (never in a thread) until its build
    is done, refused or timed out. Used from the event loop only: it needs no lock."""

    def __init__(
        self,
        workers: int,
        time_limit: float,
        memory_mb: int,
        *,
        queue: int = 16,
        per_owner: int = 4,
        running_per_owner: int = 1,
    ):
        self.time_limit = time_limit
        self.memory_mb = memory_mb
        self.queue, self.per_owner = queue, per_owner
        self.running_per_owner = running_per_owner
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(PRELOAD)
        self._slots = [_Slot(context, memory_mb * 2**20) for _ in range(workers)]
        self._free: list[_Slot] = list(self._slots)
        # each owner's waiting builds, and when it was last given a process (turns: the
        # owner served longest ago goes first)
        self._waiting: dict[str, deque[asyncio.Future[_Slot]]] = {}
        self._served: dict[str, int] = {}
        self._turns = 0
        self._running: Counter[str] = Counter()
        self._held: Counter[str] = Counter()  # running or waiting, per owner

    @property
    def retry_after(self) -> int:
        return max(1, math.ceil(self.time_limit / 2))

    async def run(self, owner: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """fn(*args, **kwargs) in a pool process (fn and its arguments picklable), owner's
        turn coming. Raises what fn raises, BuildRefused at a limit, BuildQuota or
        BuildBusy at once when owner's share or the queue is full."""
        if self._held[owner] >= self.per_owner:
            raise BuildQuota(
                f"you have {self._held[owner]} workspace builds running or waiting, the "
                "limit; retry when one has finished",
                self.retry_after,
            )
        if sum(len(q) for q in self._waiting.values()) >= self.queue:
            raise BuildBusy(
                f"{self.queue} workspace builds are waiting for a builder, the limit; retry later",
                self.retry_after,
            )
        self._held[owner] += 1
        try:
            slot = await self._turn(owner)
            try:
                return await self._run(slot, fn, args, kwargs)
            finally:
                self._running[owner] -= 1
                self._free.append(slot)
                self._dispatch()
        finally:
            self._held[owner] -= 1
            if self._held[owner] <= 0:
                del self._held[owner]

    async def _turn(self, owner: str) -> _Slot:
        future: asyncio.Future[_Slot] = asyncio.get_running_loop().create_future()
        self._waiting.setdefault(owner, deque()).append(future)
        self._dispatch()
        try:
            return await future
        except asyncio.CancelledError:  # the request went away while it waited
            if future.done() and not future.cancelled():  # its slot had just been given
                self._running[owner] -= 1
                self._free.append(future.result())
            else:
                waiting = self._waiting.get(owner)
                if waiting is not None and future in waiting:
                    waiting.remove(future)
                    if not waiting:
                        del self._waiting[owner]
            self._dispatch()
            raise

    def _dispatch(self) -> None:
        """Give free processes to the waiting builds, owners in turn; an owner at its
        running share waits for one of its own builds to end."""
        while self._free:
            ready = [o for o in self._waiting if self._running[o] < self.running_per_owner]
            if not ready:
                return
            owner = min(ready, key=lambda o: self._served.get(o, -1))
            waiting = self._waiting[owner]
            future = waiting.popleft()
            if not waiting:
                del self._waiting[owner]
            self._turns += 1
            self._served[owner] = self._turns
            if not self._held[owner] > 1:
                self._served.pop(owner)  # nothing more of its own: forgotten
            self._running[owner] += 1
            future.set_result(self._free.pop())

    async def _run(self, slot: _Slot, fn: Callable[..., T], args: Any, kwargs: Any) -> T:
        limit = self.time_limit
        too_long = BuildRefused(
            f"building the workspace took longer than the limit of {limit:g} s: use a "
            "coarser pitch, or a smaller or simpler part"
        )
        died = BuildRefused(
            "the workspace builder stopped on this input (its process died): use a "
            "coarser pitch, or a smaller or simpler part"
        )
        try:  # started (at once but for the first builds)
            await asyncio.wait_for(_shielded(slot.pid), START)
            future = slot.executor.submit(_call, fn, args, kwargs, limit)
        except (BrokenProcessPool, TimeoutError):  # killed from outside, or did not start
            slot.replace()
            raise died from None
        try:
            return await asyncio.wait_for(_shielded(future), limit + GRACE)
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
