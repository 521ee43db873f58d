"""crdesign compare: runs side by side (lengths, objective, reachability, time, settings)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def load_runs(run_dirs: list[str]) -> list[tuple[str, dict[str, Any]]]:
    """(label, result.json) of each run directory; ValueError names a folder without one."""
    out = []
    for d in run_dirs:
        path = Path(d) / "result.json"
        if not path.is_file():
            raise ValueError(f"{path} is missing: give run directories crdesign optimize wrote")
        out.append((Path(d).name or str(d), json.loads(path.read_text())))
    return out


def comparison(runs: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """The table of runs: one column per run; rows of settings that differ, the objective,
    reachability, feasibility, wall time, and each design length."""
    labels = [label for label, _ in runs]
    settings = [
        {
            **r["settings"],
            "seed": r["seed"],
            "problem": r["problem"]["name"],
            "objective": r["problem"]["objective"],
        }
        for _, r in runs
    ]
    keys = sorted({k for s in settings for k in s})
    differ = [k for k in keys if len({json.dumps(s.get(k)) for s in settings}) > 1]
    rows: list[list[Any]] = [[k, *[s.get(k) for s in settings]] for k in differ]
    bests = [r.get("best") or r.get("best_infeasible") or {} for _, r in runs]
    unit = {r["problem"]["unit"] for _, r in runs}
    rows.append([f"objective ({'/'.join(sorted(unit))})", *[b.get("objective") for b in bests]])
    rows.append(["reachability %", *[None if not b else 100 * b["reachability"] for b in bests]])
    rows.append(["feasible", *[b.get("feasible") for b in bests]])
    rows.append(["wall time s", *[r["wall_seconds"] for _, r in runs]])
    rows.append(["generations", *[r["generations_done"] for _, r in runs]])
    names: list[str] = []
    for b in bests:
        names += [n for n in (b.get("lengths") or {}) if n not in names]
    for n in names:
        rows.append([f"{n} cm", *[(b.get("lengths") or {}).get(n) for b in bests]])
    return {"runs": labels, "differ": differ, "rows": rows}


def format_table(table: dict[str, Any]) -> str:
    """The comparison as aligned text."""

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3f}"
        return "–" if v is None else str(v)

    lines = [["", *table["runs"]], *[[r[0], *map(cell, r[1:])] for r in table["rows"]]]
    widths = [max(len(line[i]) for line in lines) for i in range(len(lines[0]))]
    return "\n".join(
        "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(line, widths, strict=True))
        )
        for line in lines
    )


def plot_runs(runs: list[tuple[str, dict[str, Any]]], path: str | Path) -> Path:
    """The runs' convergence curves on one plot (core.report.plot_convergence)."""
    from core.run.report import plot_convergence

    unit = "/".join(sorted({r["problem"]["unit"] for _, r in runs}))
    histories = {label: [r["history"]] for label, r in runs}
    plot_convergence(histories, unit, Path(path), "runs compared")
    return Path(path)
