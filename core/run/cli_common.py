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


def load_kernels(quiet: bool, objectives: list[str]) -> None:
    """Load the compiled kernels a run of these objectives uses here, before the pool forks
    (its workers inherit them). A first run on a machine compiles them, for tens of seconds:
    it says so at once, naming the parts, instead of sitting at 0 % without a word."""
    import time

    from core.run.warm import warm_up

    def notice(parts: list[str]) -> None:
        if not quiet:
            print(
                f"compiling the engine's kernels ({', '.join(parts)}; side by side): the first "
                "run on this machine does it once, later runs load them in a second",
                file=sys.stderr,
            )

    t0 = time.perf_counter()
    warm_up(objectives, on_compile=notice)
    took = time.perf_counter() - t0
    if not quiet and took > COMPILE_NOTICE_S:
        print(f"kernels ready in {took:.0f} s", file=sys.stderr)
