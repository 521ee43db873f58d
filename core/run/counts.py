"""Which joint count to build: one run per count of a problem whose joint count is a range,
and the summary that compares them (the best design of every count, the overall best).

Every count's best is certified exactly as a single run's best is (its report is that run's
report, in a folder of its own); the summary only gathers them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from core.run.report import pyplot


def count_folder(out: Path, count: int) -> Path:
    """The report folder of one count's run inside the summary's folder."""
    return out / f"joints-{count}"


def summary(name: str, results: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """The comparison of the counts' results of problem name (result.json dicts, as
    write_report writes, keyed by joint count): per count its best (or null) with the
    objective, reachability and lengths, and the overall best: the lowest objective among
    the feasible bests (ties: the fewer joints)."""
    if not results:
        raise ValueError("no joint count was run")
    any_result = next(iter(results.values()))
    problem = any_result["problem"]
    rows = []
    for count in sorted(results):
        res = results[count]
        best = res["best"]
        rows.append(
            {
                "joints": count,
                "best": None
                if best is None
                else {k: best[k] for k in ("objective", "reachability", "lengths", "x")},
                "result": f"{count_folder(Path('.'), count).as_posix()}/result.json",
                "evaluations": res["evaluations_done"],
                "wall_seconds": res["wall_seconds"],
            }
        )
    feasible = [r for r in rows if r["best"] is not None]
    key = lambda r: (r["best"]["objective"], r["joints"])  # noqa: E731
    overall = min(feasible, key=key) if feasible else None
    best = (
        None
        if overall is None
        else {"joints": overall["joints"], **overall["best"], "result": overall["result"]}
    )
    return {
        "problem": {"name": name, **{k: problem[k] for k in ("objective", "unit", "alpha")}},
        "joint_counts": [r["joints"] for r in rows],
        "by_joints": rows,
        "best": best,
        "evaluations_done": sum(r["evaluations"] for r in rows),
        "wall_seconds": sum(r["wall_seconds"] for r in rows),
    }


def write_summary(name: str, results: dict[int, dict[str, Any]], out: Path) -> dict[str, Any]:
    """result.json (the summary) and joint_counts.png in out; the summary."""
    s = summary(name, results)
    out.mkdir(parents=True, exist_ok=True)
    (out / "result.json").write_text(json.dumps(s, indent=1))
    plot_counts(s, out / "joint_counts.png")
    return s


def plot_counts(s: dict[str, Any], path: Path) -> None:
    """The best objective of every joint count (a gap where a count found no feasible
    design), the overall best marked."""
    plt = pyplot()
    from matplotlib.ticker import MaxNLocator

    rows = s["by_joints"]
    counts = np.array([r["joints"] for r in rows])
    values = np.array([np.nan if r["best"] is None else r["best"]["objective"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=120)
    ax.plot(counts, values, marker="o", color="tab:blue", label="best feasible design")
    for c, v in zip(counts, values, strict=True):
        if np.isnan(v):
            ax.annotate(
                "none feasible",
                (c, np.nanmin(values) if np.isfinite(values).any() else 0),
                ha="center",
                color="tab:red",
                fontsize=8,
            )
    if s["best"] is not None:
        ax.plot(
            [s["best"]["joints"]],
            [s["best"]["objective"]],
            marker="*",
            ms=16,
            color="tab:orange",
            ls="none",
            label="overall best",
        )
    p = s["problem"]
    ax.set_xlabel("joints")
    ax.set_ylabel(f"{p['objective']} ({p['unit']})")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"{p['name']}: the best design of every joint count")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
