"""GET /v1/jobs/{id}/export and /poses.csv: a succeeded job's design as CAD and its poses."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from api_helpers import ALICE, BOB, submit

CRDESIGN = Path(sys.executable).with_name("crdesign")
DATA = Path(__file__).resolve().parents[2] / "core" / "problem" / "builtins" / "data"


@pytest.fixture(scope="module")
def bracket_result(tmp_path_factory) -> dict:
    """The result of a short run on the bracket example (placed CAD part, mm)."""
    out = tmp_path_factory.mktemp("bracket") / "run"
    subprocess.run([CRDESIGN, "optimize", str(DATA / "bracket.yaml"), "--population", "8",
                    "--generations", "2", "--workers", "1", "--quiet", "--out", str(out)],
                   check=True, capture_output=True, timeout=600)  # fmt: skip
    return json.loads((out / "result.json").read_text())


def test_export_of_a_succeeded_job(client, store, bracket_result):
    jid = submit(client)["id"]
    r = client.get(f"/v1/jobs/{jid}/export", headers=ALICE)
    assert r.status_code == 409 and "queued" in r.json()["detail"]
    store.transition(jid, result=bracket_result, state="succeeded")
    assert client.get(f"/v1/jobs/{jid}/export", headers=BOB).status_code == 404
    r = client.get(f"/v1/jobs/{jid}/export?format=stl&units=cm&diameter=2", headers=ALICE)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "model/stl"
    assert r.headers["content-disposition"] == 'attachment; filename="bracket-home.stl"'
    mesh = trimesh.load(io.BytesIO(r.content), file_type="stl", force="mesh")
    length = float(np.sum(bracket_result["best"]["joint_lengths"]))
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(np.pi * length, rel=0.005)  # r = 1 cm
    # the placement undone: the robot's base at (-5, 60, 9) cm of the part's file
    assert np.linalg.norm(mesh.vertices - [-5.0, 60.0, 9.0], axis=1).min() < 1e-6
    r = client.get(f"/v1/jobs/{jid}/export?format=step&pose=99999", headers=ALICE)
    assert r.status_code == 422 and "id of a reached target" in r.json()["detail"]
    assert client.get(f"/v1/jobs/{jid}/export?format=dxf", headers=ALICE).status_code == 422


def test_step_export_and_the_pose_table(client, store, bracket_result):
    jid = submit(client)["id"]
    store.transition(jid, result=bracket_result, state="succeeded")
    rows = bracket_result["best"]["poses"]["rows"]
    target = next(r[0] for r in rows if r[4])
    r = client.get(f"/v1/jobs/{jid}/export?pose={target}", headers=ALICE)
    assert r.status_code == 200 and r.headers["content-type"] == "model/step"
    assert r.content.startswith(b"ISO-10303-21")
    r = client.get(f"/v1/jobs/{jid}/poses.csv", headers=ALICE)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    lines = r.text.splitlines()
    assert lines[0].split(",") == bracket_result["best"]["poses"]["columns"]
    assert len(lines) == len(rows) + 1


def test_the_report_of_a_job(client, store, bracket_result):
    jid = submit(client)["id"]
    assert client.get(f"/v1/jobs/{jid}/report.html", headers=ALICE).status_code == 409
    store.transition(jid, result=bracket_result, state="succeeded")
    r = client.get(f"/v1/jobs/{jid}/report.html", headers=ALICE)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "Motor sizing" in r.text and r.text.count('src="data:image/png;base64,') == 2
    assert "http://" not in r.text and "https://" not in r.text  # nothing to fetch


def test_compare_tables_succeeded_jobs_as_crdesign_compare_does(client, store, bracket_result):
    from core.handoff.compare import comparison

    first, second, queued = (submit(client)["id"] for _ in range(3))
    other = json.loads(json.dumps(bracket_result))
    other["seed"], other["wall_seconds"] = 7, 1.5
    other["best"]["objective"] += 1.0
    store.transition(first, result=bracket_result, state="succeeded")
    store.transition(second, result=other, state="succeeded")
    r = client.get(f"/v1/compare?job={first}&job={second}", headers=ALICE)
    assert r.status_code == 200, r.text
    body = r.json()
    table = comparison([(first, bracket_result), (second, other)])
    assert body["runs"] == [first, second] and body["differ"] == ["seed"] == table["differ"]
    assert body["rows"] == json.loads(json.dumps(table["rows"]))
    objective = next(row for row in body["rows"] if row[0].startswith("objective"))
    assert objective[2] == objective[1] + 1.0
    assert next(row for row in body["rows"] if row[0] == "wall time s")[2] == 1.5
    history = [[h["generation"], h["best_objective"]] for h in bracket_result["history"]]
    assert body["curves"] == {first: history, second: history}
    # refusals: one job, a repeated one, another owner's, one not succeeded
    for query, code in [(f"job={first}", 422), (f"job={first}&job={first}", 422),
                        (f"job={first}&job={queued}", 409)]:  # fmt: skip
        assert client.get(f"/v1/compare?{query}", headers=ALICE).status_code == code, query
    r = client.get(f"/v1/compare?job={first}&job={second}", headers=BOB)
    assert r.status_code == 404 and r.json() == {"detail": "job not found"}
