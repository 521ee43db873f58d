"""Loading the compiled kernels before a run, and compiling them on a machine's first run.

numba compiles a kernel once per machine and keeps it on disk (``cache=True``); every later
process loads it in well under a second. The kernels fall into three parts, each warmed by
one small call: ``reach`` (forward kinematics, the sample hits and position IK: a fast
evaluation), ``statics`` (the joint torques of given poses: motor sizing and the pose table)
and ``torque`` (torque-minimising IK, the torque objective). A first run compiles the parts it
needs side by side, the longest in a second process, as the parts share no compiled kernel
that takes long; then this process loads the rest from disk, before the run's pool forks.

``python -m core.run.warm PART...`` compiles parts in a process of its own.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from typing import Any

from core.problem import OBJECTIVES, Problem, objective_kind

PARTS = ("reach", "statics", "torque")


def _robot_and_workspace() -> tuple[Any, Any]:
    from core.problem import Robot
    from core.workspace import Workspace

    robot = Robot(
        lengths=((5.0, 10.0, 0.0),) * 3,
        free=((0, 0),),
        lower=(1.0,),
        upper=(10.0,),
        r_min=(10.0, 8.0, 8.0),
        base_tangent=(0.0, 1.0, 0.0),
        base_normal=(0.0, 0.0, 1.0),
    )
    return robot, Workspace.from_points([[0.0, 40.0, 5.0], [0.0, 30.0, 20.0]])


def _evaluate(objective: str) -> None:
    robot, ws = _robot_and_workspace()
    Problem("warm-up", robot, ws, objective, alpha=50.0).evaluate([5.0], mode="fast")


def _reach() -> None:
    _evaluate("total_length")


def _statics() -> None:
    import numpy as np

    from core.torque import tip_and_torques

    robot, _ = _robot_and_workspace()
    lengths = np.array(robot.lengths_of([5.0]))
    tip_and_torques(lengths, np.full((2, 3), 0.01), np.zeros((2, 3)), robot.frame0)


def _torque() -> None:
    import numpy as np

    from core.torque import min_torque_ik

    robot, ws = _robot_and_workspace()
    lengths = np.array(robot.lengths_of([5.0]))
    min_torque_ik(lengths, robot.r_min, robot.frame0, ws.points)


WARM: dict[str, Callable[[], None]] = {"reach": _reach, "statics": _statics, "torque": _torque}


def _kernel(part: str) -> Any:
    """The part's longest-compiling kernel: its cache entry says whether the part is compiled."""
    if part == "reach":
        from core.ik.position import _dls_batch

        return _dls_batch
    if part == "statics":
        from core.torque.statics import torques_batch_kernel

        return torques_batch_kernel
    from core.torque.kernels import solve_batch_kernel

    return solve_batch_kernel


def compiled(part: str) -> bool:
    """Whether this machine has the part's kernels on disk for the current source (a kernel
    whose source changed since counts as not compiled). When numba's cache cannot be read,
    the answer is True: the part then compiles where it is first used, as without this."""
    try:
        cache = _kernel(part)._cache._cache_file
        return bool(cache._load_index())
    except Exception:
        return True


def parts_for(objectives: Iterable[str]) -> list[str]:
    """The parts a run of these objectives uses: every run reaches targets and sizes its
    motors; a torque objective also solves torque-minimising IK."""
    torque = any(objective_kind(o).name == "total_min_torque" for o in objectives)
    return ["reach", "statics", *(["torque"] if torque else [])]


def warm_up(
    objectives: Iterable[str] = tuple(OBJECTIVES),
    on_compile: Callable[[list[str]], None] | None = None,
) -> float:
    """Load the kernels a run of these objectives uses into this process (all objectives by
    default, as a service worker serves any), so that the first real evaluation, here or in
    a forked worker, is not slower. Parts not yet compiled on this machine compile side by
    side first; on_compile(parts) is called before, so a command can say so. Seconds."""
    t0 = time.perf_counter()
    objectives = list(objectives)
    parts = parts_for(objectives)
    cold = [p for p in parts if not compiled(p)]
    if cold and on_compile is not None:
        on_compile(cold)
    # the last part (the torque solver's, the longest, when there is one) compiles in a
    # process beside this one, which compiles the others
    helper = None
    if len(cold) > 1:
        cmd = [sys.executable, "-m", "core.run.warm", cold[-1]]
        helper = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    here = cold[:-1] if helper else cold
    try:
        for part in here:
            WARM[part]()
    finally:
        if helper is not None:
            helper.wait()
    for part in parts:
        if part not in here:
            WARM[part]()
    for objective in objectives:
        _evaluate(objective)
    return time.perf_counter() - t0


def main(argv: list[str]) -> int:
    for part in argv:
        if part not in WARM:
            print(f"unknown part {part!r}; parts: {', '.join(PARTS)}", file=sys.stderr)
            return 2
        WARM[part]()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
