"""Mutation check: break the product on purpose, one break at a time, and see the tests fail.

Run it as ``./dev mutate`` (docs/TESTING.md). Each break is a named patch: a code snippet that
occurs exactly once across core/, api/ and worker/ (found by searching, not by a path or a
line, so it survives modules moving), its replacement, and the tests that must catch it. The
repository is copied once to a temporary directory (the real tree is never edited); every
break is applied to the copy, its tests run there, and the file is restored. A break is
*caught* when its tests fail, *missed* when they pass; anything else (the tests not running
at all) is an error. First the tests of every break must pass on the unbroken copy.

    python tests/mutate.py [--list] [NAME ...]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("core", "api", "worker")
SKIP = {".git", ".venv", "runs", ".mypy_cache", ".ruff_cache", ".pytest_cache", "output"}


@dataclass(frozen=True)
class Break:
    name: str
    what: str
    snippet: str
    replacement: str
    tests: tuple[str, ...]


CERTS = "tests/core/test_certificates.py"
RETAIN_API = "tests/api/test_api_retention_and_guard.py"
RETAIN_WORKER = "tests/worker/test_retention.py"

BREAKS = (
    Break(
        "replay-accepts-all",
        "the certificate replay's tip test accepts every certificate",
        "        ok[ok] = in_target(ws, tips, targets[ok], eps)\n",
        "        pass\n",
        (CERTS,),
    ),
    Break(
        "in-target-only-finite",
        "in_target returns only whether the tip is finite",
        "    return ok & finite\n",
        "    return finite\n",
        (CERTS,),
    ),
    Break(
        "replay-no-clearance",
        "the clearance half of the replay removed",
        "            ok[idx] = self.obstacles.clear(lengths, kappa[idx], theta[idx], frame0)\n",
        "            pass\n",
        (CERTS,),
    ),
    Break(
        "replay-no-curvature-bounds",
        "the replay no longer holds curvatures to [0, 1/r_min]",
        "    ok = np.all((kappa >= 0.0) & (kappa <= kmax), axis=1)\n",
        "    ok = np.all(np.isfinite(kappa), axis=1)\n",
        (CERTS,),
    ),
    Break(
        "cone",
        "the approach cone's exact test accepts any direction",
        "        return (c >= self.cos_max) & np.all(np.isfinite(tangents), axis=1)\n",
        "        return np.all(np.isfinite(tangents), axis=1)\n",
        (CERTS, "tests/core/test_constraints.py::test_approach_cone"),
    ),
    Break(
        "clearance-kernel",
        "the compiled centre-line walk never finds a point too close",
        "                        if d < clearance:\n"
        "                            return False\n"
        "                        free = d - clearance\n",
        "                        free = d - clearance\n",
        ("tests/core/test_constraints.py::test_clearance_kernels_against_the_reference",),
    ),
    Break(
        "seed-cells-unordered",
        "a target's seed cells are taken in scan order, not nearest centre first",
        "    order = np.lexsort((o[:, 2], o[:, 1], o[:, 0], (o**2).sum(axis=1)))\n",
        "    order = np.lexsort((o[:, 2], o[:, 1], o[:, 0]))\n",
        ("tests/core/test_seeds.py::test_ring_offsets_run_outwards_by_centre_distance",),
    ),
    Break(
        "seed-no-fallback",
        "a target with too few seed cells keeps the cells' unset seeds instead of the KD tree's",
        "            sk[few], st[few] = self.nearest(targets[few], first, last)\n",
        "            pass\n",
        ("tests/core/test_seeds.py",),
    ),
    Break(
        "penalty",
        "the penalty rewards reachability above alpha instead of punishing the shortfall",
        "    shortfall = np.maximum(0.0, np.asarray(alpha_pct, dtype=float) - theta_pct)\n",
        "    shortfall = np.maximum(0.0, theta_pct - np.asarray(alpha_pct, dtype=float))\n",
        (
            "tests/core/test_optim.py::test_penalty_fitness_percent_units",
            "tests/core/test_problem.py::test_penalty_fitness_uses_percent",
        ),
    ),
    Break(
        "ownership",
        "any owner's job is returned as the caller's",
        '        return j if j is not None and j["owner"] == owner else None\n',
        "        return j\n",
        ("tests/api/test_api_jobs.py::test_others_jobs_and_missing_ones_are_not_found",),
    ),
    Break(
        "idempotency",
        "a repeated idempotency key creates a new job",
        "  if old then return {'exists', old} end\n",
        "  if false then return {'exists', old} end\n",
        (
            "tests/api/test_api_jobs.py::"
            "test_a_retry_with_the_same_idempotency_key_returns_the_same_job",
        ),
    ),
    Break(
        "upload-cap",
        "the upload route reads files of any size",
        "        if size > limit:\n            raise _too_large(limit)\n",
        "        pass\n",
        ("tests/api/test_api_workspaces.py::test_uploads_over_the_limit_are_refused",),
    ),
    Break(
        "retention-default-0",
        "the retention default is 0 days (finished jobs kept for ever)",
        "    retention_days: float = Field(30.0, ge=0)\n",
        "    retention_days: float = Field(0.0, ge=0)\n",
        (RETAIN_API, RETAIN_WORKER),
    ),
    Break(
        "api-retention-not-passed",
        "api/main.py builds its store without the retention setting",
        "        retention=settings.retention_seconds,\n        patience=settings.redis_timeout,",
        "        patience=settings.redis_timeout,",
        (RETAIN_API,),
    ),
    Break(
        "readyz-needs-a-worker",
        "/readyz answers 503 without a live worker (API pods would leave the Service)",
        "    if not ready.redis:\n",
        "    if not (ready.redis and ready.workers):\n",
        ("tests/api/test_api_health.py::test_readyz_needs_redis_not_a_worker",),
    ),
    Break(
        "worker-retention-not-passed",
        "worker/tasks.py builds its store without the retention setting",
        "        settings.redis_url, retention=settings.retention_seconds, "
        "patience=settings.redis_patience\n",
        "        settings.redis_url, patience=settings.redis_patience\n",
        (RETAIN_WORKER,),
    ),
    Break(
        "content-length-precheck",
        "the guard no longer refuses on the declared Content-Length",
        "        if declared.isdigit() and int(declared) > cap:\n",
        "        if False:\n",
        (RETAIN_API,),
    ),
    Break(
        "build-time-limit",
        "a workspace build runs without its time limit",
        "    signal.setitimer(signal.ITIMER_REAL, limit)\n",
        "    signal.setitimer(signal.ITIMER_REAL, 0)\n",
        (
            "tests/api/test_api_hardening.py::"
            "test_an_upload_whose_voxelising_runs_too_long_is_stopped",
        ),
    ),
    Break(
        "warm-up-evaluates-nothing",
        "warm_up evaluates no design (the kernels stay cold)",
        '.evaluate([5.0], mode="fast")\n',
        ".objective\n",
        ("tests/core/test_runner.py::test_warm_up_evaluates_both_objectives",),
    ),
    Break(
        "design-picture-no-reached",
        "design.png draws no reached target",
        '    ax.scatter(*pts[r].T, s=size, c="tab:green"',
        '    ax.scatter(*pts[r][:0].T, s=size, c="tab:green"',
        ("tests/core/test_cli.py::test_optimize_writes_the_report_and_resumes",),
    ),
    Break(
        "convergence-picture-no-line",
        "convergence.png draws no line",
        '        ax.plot(gens, mean, marker="o", ms=3, label=label or "best feasible")\n',
        '        ax.plot(gens[:0], mean[:0], marker="o", ms=3, label=label or "best feasible")\n',
        ("tests/core/test_cli.py::test_optimize_writes_the_report_and_resumes",),
    ),
    Break(
        "job-id-check",
        "any string passes for a job id, a store key's suffix included",
        "    return _ID.fullmatch(value) is not None\n",
        "    return True\n",
        ("tests/system/test_hostile.py::test_a_job_id_with_a_key_suffix_is_not_found",),
    ),
)


def sources(root: Path) -> list[Path]:
    """Every text file of the product (Python and the store's scripts) under root."""
    out = []
    for pkg in PACKAGES:
        for p in sorted((root / pkg).rglob("*")):
            if p.is_file() and p.suffix in {".py", ".lua"} and "__pycache__" not in p.parts:
                out.append(p)
    return out


def locate(root: Path, snippet: str) -> Path:
    """The one file that holds snippet exactly once; SystemExit otherwise."""
    found = [(p, p.read_text().count(snippet)) for p in sources(root)]
    found = [(p, n) for p, n in found if n]
    if len(found) != 1 or found[0][1] != 1:
        where = ", ".join(f"{p.relative_to(root)} x{n}" for p, n in found) or "nowhere"
        raise SystemExit(f"snippet must occur exactly once in {PACKAGES}, found {where}:\n"
                         f"{snippet}")  # fmt: skip
    return found[0][0]


def copy_tree(dest: Path) -> None:
    # __pycache__ is copied with its timestamps, so numba's cached kernels stay valid there
    def ignore(d: str, names: list[str]) -> set[str]:
        return {n for n in names if n in SKIP}

    shutil.copytree(ROOT, dest, ignore=ignore, symlinks=True, dirs_exist_ok=True)


def run_tests(copy: Path, tests: tuple[str, ...], timeout: float) -> tuple[int, float, str]:
    env = {**os.environ, "PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True,
                           timeout=timeout)  # fmt: skip
    except subprocess.TimeoutExpired:
        return -1, time.monotonic() - t0, "timed out"
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    return p.returncode, time.monotonic() - t0, lines[-1] if lines else p.stderr[-300:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="only these breaks (default: all)")
    ap.add_argument("--list", action="store_true", help="list the breaks and exit")
    ap.add_argument("--timeout", type=float, default=900.0, help="s per pytest run")
    args = ap.parse_args(argv)
    chosen = [b for b in BREAKS if not args.names or b.name in args.names]
    if args.list:
        for b in BREAKS:
            print(f"{b.name:30s} {b.what}")
        return 0
    unknown = set(args.names) - {b.name for b in BREAKS}
    if unknown:
        raise SystemExit(f"unknown breaks: {', '.join(sorted(unknown))}")
    for b in chosen:  # every snippet found before anything runs
        locate(ROOT, b.snippet)
    with tempfile.TemporaryDirectory(prefix="crdesign-mutate-") as tmp:
        copy = Path(tmp) / "repo"
        copy_tree(copy)
        probe = subprocess.run(
            [sys.executable, "-c", "import core; print(core.__file__)"], cwd=copy,
            env={**os.environ, "PYTHONPATH": str(copy)}, capture_output=True, text=True,
        )  # fmt: skip
        if not probe.stdout.strip().startswith(str(copy)):
            raise SystemExit(f"the copy's core is not the one imported: {probe.stdout}")
        union = tuple(dict.fromkeys(t for b in chosen for t in b.tests))
        rc, took, tail = run_tests(copy, union, args.timeout)
        print(f"baseline (unbroken copy): {tail} [{took:.0f} s]", flush=True)
        if rc != 0:
            print("the tests fail without any break: fix them first", file=sys.stderr)
            return 2
        results = []
        for b in chosen:
            path = locate(copy, b.snippet)
            original = path.read_text()
            stat = path.stat()
            path.write_text(original.replace(b.snippet, b.replacement))
            try:
                rc, took, tail = run_tests(copy, b.tests, args.timeout)
            finally:
                path.write_text(original)
                os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
            verdict = "caught" if rc == 1 else "MISSED" if rc == 0 else f"error (rc {rc})"
            results.append(verdict)
            rel = path.relative_to(copy)
            print(f"{verdict:8s} {b.name:28s} {rel} [{took:.0f} s] {b.what}; {tail}", flush=True)
        caught = results.count("caught")
        print(f"{caught} of {len(results)} breaks caught")
        return 0 if caught == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
