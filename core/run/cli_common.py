"""What the in-process commands share: reading a problem argument, refusing in one line, and
loading the compiled kernels with a word when that means compiling them."""

from __future__ import annotations

import sys


def problem_arg(arg: str):
    """A built-in problem by name, or a problem spec file (YAML or JSON)."""
    from core.spec import problem_from_arg

    return problem_from_arg(arg)


def spec_arg(arg: str):
    from core.spec import spec_from_arg

    return spec_from_arg(arg)


def fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


COMPILE_NOTICE_S = 1.5  # a kernel load slower than this is a compilation: say so


def load_kernels(quiet: bool) -> None:
    """Load the compiled kernels here before the pool forks (its workers inherit them), and
    say so when that means compiling them: a first run on a machine does it once, for tens of
    seconds, and would otherwise sit at 0 % without a word."""
    import threading
    import time

    from core.run.runner import warm_up

    def notice() -> None:
        text = (
            "compiling the engine's kernels: the first run on this machine does it once "
            "(about half a minute); later runs load them in a second"
        )
        print(text, file=sys.stderr)

    timer = threading.Timer(COMPILE_NOTICE_S, notice)
    if not quiet:
        timer.start()
    t0 = time.perf_counter()
    warm_up()
    timer.cancel()
    took = time.perf_counter() - t0
    if not quiet and took > COMPILE_NOTICE_S:
        print(f"kernels ready in {took:.0f} s", file=sys.stderr)
