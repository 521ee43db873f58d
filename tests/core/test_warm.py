"""The kernels' first compilation: which parts a run needs, how a process tells whether a
part is compiled on this machine, and that a part compiled in its own process is on disk
for the next one (what the side-by-side first run relies on)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from core.problem import OBJECTIVES
from core.run.warm import PARTS, compiled, main, parts_for, warm_up

ROOT = Path(__file__).resolve().parents[2]


def _in_fresh_process(code: str, cache: Path) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_a_length_run_compiles_no_torque_solver():
    assert parts_for(["total_length"]) == ["reach", "statics"]
    assert parts_for(["total_min_torque"]) == ["reach", "statics", "torque"]
    assert parts_for(OBJECTIVES) == list(PARTS)


def test_warm_parts_read_as_compiled_and_a_cold_cache_as_not(tmp_path):
    warm_up(["total_length"])
    assert compiled("reach") and compiled("statics")
    probe = "from core.run.warm import PARTS, compiled; print([compiled(p) for p in PARTS])"
    assert _in_fresh_process(probe, tmp_path) == str([False] * 3)


def test_a_part_compiled_in_its_own_process_is_loaded_by_the_next(tmp_path):
    """`python -m core.run.warm statics` (what a first run starts beside itself) leaves the
    statics kernels on disk and compiles nothing else."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "core.run.warm", "statics"]
    subprocess.run(cmd, env=env, check=True, timeout=300)
    probe = "from core.run.warm import PARTS, compiled; print([compiled(p) for p in PARTS])"
    assert _in_fresh_process(probe, tmp_path) == str([False, True, False])


def test_an_unknown_part_is_refused(capsys):
    assert main(["reach-all"]) == 2
    assert capsys.readouterr().err == "unknown part 'reach-all'; parts: reach, statics, torque\n"
