"""report.html: one self-contained page of a run (what was asked, what was found, how sure)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

STYLE = """body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:60em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.2em}td,th{border:1px solid #ccc;padding:.2em .6em;
text-align:right}th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
img{max-width:100%}code{background:#f3f3f3;padding:0 .2em}h2{margin-top:1.6em}"""


def _e(v: Any) -> str:
    return html.escape(str(v))


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) < 1e-3 or abs(v) >= 1e5 else f"{v:.{digits}f}"
    return _e(v)


def _table(head: list[str], rows: list[list[Any]]) -> str:
    th = "".join(f"<th>{_e(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{_num(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{th}</tr>{body}</table>"


def _image(path: Path, alt: str) -> str:
    """A PNG inlined as a data URI (the page fetches nothing)."""
    if not path.is_file():
        return ""
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<p><img alt="{_e(alt)}" src="data:image/png;base64,{data}"></p>'


def _page(title: str, parts: list[str]) -> str:
    """One self-contained HTML page of these parts, with the report's style."""
    body = "\n".join(parts)
    return (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{_e(title)}</title><style>{STYLE}</style></head>"
        f"<body>\n{body}\n</body></html>\n"
    )


def report_html(result: dict[str, Any], out_dir: Path) -> str:
    """The page of a result dict (core.report.result_dict) whose pictures are in out_dir."""
    p = result["problem"]
    ws = p["workspace"]
    key = "best" if result.get("best") else "best_infeasible"
    best = result.get(key) or {}
    parts = [f"<h1>crdesign run: {_e(p['name'])}</h1>", "<h2>The problem</h2>"]
    parts.append(
        _table(
            ["", ""],
            [
                [
                    "workspace",
                    f"{ws['kind']} {ws['source']}, {ws['n_targets']} targets, pitch "
                    f"{ws['pitch']:g} cm, bounds {ws['bounds']} cm",
                ],
                ["objective", f"{p['objective']} ({p['unit']})"],
                ["required reachability alpha", f"{p['alpha']:g} %"],
                ["penalty sigma, epsilon", f"{p['sigma']:g}, {p['epsilon']:g} cm"],
                ["constraints", json.dumps(p["constraints"]) if p.get("constraints") else "none"],
                ["placement of the workspace file", json.dumps(p.get("placement"))],
                ["settings", json.dumps(result["settings"])],
                ["seed", result["seed"]],
                ["evaluator fingerprint", result.get("fingerprint") or "not recorded"],
                [
                    "generations, evaluations, wall time",
                    f"{result['generations_done']}, {result['evaluations_done']}, "
                    f"{result['wall_seconds']:.1f} s",
                ],
            ],
        )
    )
    parts.append("<h3>Robot bounds (cm)</h3>")
    parts.append(
        _table(
            ["length", "lower", "upper"],
            [
                [n, lo, hi]
                for n, lo, hi in zip(p["design_variables"], p["lower"], p["upper"], strict=True)
            ],
        )
    )
    parts.append("<h2>The result</h2>")
    if not best:
        parts.append("<p>No design was found.</p>")
    else:
        reached = sum(best.get("reached") or [])
        word = "feasible" if best["feasible"] else "not feasible (best infeasible design)"
        parts.append(
            f"<p>Objective <b>{_num(best['objective'])} {_e(p['unit'])}</b>, reachability "
            f"<b>{100 * best['reachability']:.2f} %</b>: {reached} of {ws['n_targets']} "
            f"targets certified, each by a configuration replayed through the forward "
            f"kinematics; {word}.</p>"
        )
        parts.append(_table(["length", "cm"], [[n, v] for n, v in best["lengths"].items()]))
        ms = best.get("motor_sizing")
        if ms:
            parts.append("<h3>Motor sizing (N m)</h3>")
            cert = ms.get("certified") or {}
            least = ms.get("least_torque") or {}
            head = ["joint", "certified peak", "at target"]
            head += ["least-torque peak", "at target"] if least else []
            head += ["worst case (any pose)", "rating"]
            rows = []
            for i, j in enumerate(ms["joints"]):
                row = [
                    j,
                    (cert.get("peak") or [None] * 99)[i],
                    (cert.get("target") or [None] * 99)[i],
                ]
                if least:
                    row += [least["peak"][i], least["target"][i]]
                rows.append([*row, ms["worst_case"][i], ms["rating"][i]])
            parts.append(_table(head, rows))
        sens = best.get("sensitivity")
        if sens:
            parts.append("<h3>Sensitivity: the reachability with one length moved</h3>")
            parts.append(
                _table(
                    ["change", "reachability %", "change (points)", "feasible"],
                    [
                        [r["change"], 100 * r["reachability"], 100 * r["delta"], r["feasible"]]
                        for r in sens["rows"]
                    ],
                )
            )
    parts.append(_image(out_dir / "convergence.png", "convergence"))
    parts.append(_image(out_dir / "design.png", "design"))
    parts.append("<p>Pose table: <code>poses.csv</code>; CAD: <code>crdesign export</code>.</p>")
    return _page(f"crdesign: {p['name']}", parts)


def front_report_html(d: dict[str, Any], out_dir: Path) -> str:
    """The page of a front's result dict (core.run.front.front_dict) whose pictures (front.png,
    and design.png of its first point) are in out_dir: the problem, then one row per
    non-dominated design with its objectives, reachability, motor rating and lengths."""
    p = d["problem"]
    ws = p["workspace"]
    objs = d["objectives"]
    parts = [f"<h1>crdesign front: {_e(p['name'])}</h1>", "<h2>The problem</h2>"]
    parts.append(
        _table(
            ["", ""],
            [
                [
                    "workspace",
                    f"{ws['kind']} {ws['source']}, {ws['n_targets']} targets, pitch "
                    f"{ws['pitch']:g} cm",
                ],
                ["objectives", ", ".join(f"{o['name']} ({o['unit']}, {o['sense']})" for o in objs)],
                ["lowest reachability on the front", f"{p['alpha']:g} %"],
                ["evaluations, wall time", f"{d['evaluations_done']}, {d['wall_seconds']:.1f} s"],
            ],
        )
    )
    parts.append(f"<h2>The front: {len(d['front'])} non-dominated feasible designs</h2>")
    parts.append(
        "<p>Each design re-evaluated: its reachability is the number of targets certified by "
        "configurations replayed through the forward kinematics.</p>"
    )
    names = p["design_variables"]
    head = [
        "#",
        *(f"{o['name']} ({o['unit']})" for o in objs),
        "reachability %",
        "motor rating (N m)",
        *(f"{n} (cm)" for n in names),
    ]
    rows = []
    for i, pt in enumerate(d["front"]):
        rating = (pt.get("motor_sizing") or {}).get("rating")
        rows.append(
            [
                i + 1,
                *(pt["objectives"][o["name"]] for o in objs),
                100 * pt["reachability"],
                "–" if rating is None else ", ".join(f"{r:.3g}" for r in rating),
                *pt["x"],
            ]
        )
    parts.append(_table(head, rows))
    parts.append(_image(out_dir / "front.png", "front"))
    parts.append(_image(out_dir / "design.png", "the first design of the front"))
    parts.append("<p>The table as CSV: <code>front.csv</code>.</p>")
    return _page(f"crdesign front: {p['name']}", parts)
