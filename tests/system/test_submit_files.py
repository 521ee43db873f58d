"""`crdesign submit` of a problem file that names files: they are uploaded, placed as the
file says, and the job equals the in-process run of the same file."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
import trimesh
import yaml
from service_harness import ALICE

from core.problem.builtins import DATA
from core.run import LocalEvaluator, Run, Settings, run_local
from core.spec import load_spec
from worker.store import JobStore

pytestmark = pytest.mark.slow
TOKEN = ALICE["Authorization"].removeprefix("Bearer ")


def crdesign(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "api.cli", *args], capture_output=True,
                          text=True, timeout=300)  # fmt: skip


def submitted(service, problem_file: Path, *options: str) -> tuple[str, dict, dict]:
    """crdesign submit problem_file with options, watched to its end: (job id, the job as the
    API shows it, which succeeded, the spec the store holds)."""
    auth = ["--server", service.url, "--token", TOKEN]
    p = crdesign("submit", str(problem_file), *options, "--watch", "--quiet", *auth)
    assert p.returncode == 0, p.stderr
    jid = p.stdout.strip().splitlines()[0]
    job = httpx.get(f"{service.url}/v1/jobs/{jid}", headers=ALICE, timeout=30).json()
    assert job["state"] == "succeeded"
    stored = JobStore.from_url(service.redis.url).spec(jid)
    assert stored is not None
    return jid, job, stored


def test_submit_uploads_the_files_a_problem_file_names(service, tmp_path: Path) -> None:
    shutil.copy(DATA / "bracket_mm.stl", tmp_path / "bracket_mm.stl")
    # a post beside the robot, in mm, placed by its own block
    trimesh.creation.box(extents=(40, 40, 400)).export(tmp_path / "post_mm.stl")
    spec = yaml.safe_load((DATA / "bracket.yaml").read_text())
    spec["workspace"]["pitch"] = 3.0
    spec["obstacles"] = [{"file": "post_mm.stl", "units": "mm", "translation": [-30, 10, 0],
                          "label": "post"}]  # fmt: skip
    spec["clearance"] = 1.0
    problem_file = tmp_path / "problem.yaml"
    problem_file.write_text(yaml.safe_dump(spec))

    jid, job, stored = submitted(
        service, problem_file, "--population", "6", "--generations", "2", "--seed", "4",
        "--algorithm", "eda",
    )  # fmt: skip
    ws = stored["problem"]["workspace"]
    assert ws["file"] is None and len(ws["id"]) == 32
    assert (ws["units"], ws["pitch"], ws["translation"]) == ("mm", 3.0, [60.0, 5.0, -9.0])
    (obstacle,) = stored["problem"]["obstacles"]
    assert obstacle["file"] is None and len(obstacle["id"]) == 32
    assert (obstacle["units"], obstacle["translation"]) == ("mm", [-30.0, 10.0, 0.0])

    # the same file in-process: the same targets, the same run
    local = load_spec(problem_file)
    problem = local.to_problem()
    assert job["n_targets"] == problem.workspace.n_targets
    settings = Settings.for_problem(local, algorithm="eda", population=6, generations=2,
                                    seed=4, mode="fast")  # fmt: skip
    with LocalEvaluator(problem, settings.mode, workers=1) as ev:
        run = run_local(Run(problem, settings), ev)
    result = httpx.get(f"{service.url}/v1/jobs/{jid}/result", headers=ALICE, timeout=30).json()
    strip = lambda hs: [{k: v for k, v in h.items() if k != "eval_seconds"} for h in hs]  # noqa: E731
    assert strip(result["history"]) == strip(json.loads(json.dumps(run.to_state()))["history"])


def test_submit_names_a_missing_file(service, tmp_path: Path) -> None:
    spec = yaml.safe_load((DATA / "bracket.yaml").read_text())
    problem_file = tmp_path / "problem.yaml"
    problem_file.write_text(yaml.safe_dump(spec))  # bracket_mm.stl is not beside it
    p = crdesign("submit", str(problem_file), "--server", service.url, "--token", TOKEN)
    assert p.returncode == 2
    assert f"cannot read {tmp_path / 'bracket_mm.stl'}: No such file or directory" in p.stderr


def test_submit_of_a_thin_step_plate_as_surface_targets(service, tmp_path: Path) -> None:
    """A 5 mm plate has no voxel at pitch 3: submit uploads it with its surface block, and
    the job runs on the same targets and approach directions as the file in-process."""
    from cad_files import step_text

    plate = step_text(trimesh.creation.box(extents=(100.0, 60.0, 5.0)), "mm")
    (tmp_path / "plate.step").write_text(plate)
    spec = {
        "name": "underside",
        "robot": {"joints": [{"base": 5, "spine": [19, 22], "top": 5, "r_min": 10}]},
        "workspace": {"file": "plate.step", "translation": [0, 0, 30],
                      "surface": {"spacing": 1.0, "faces": {"normal": [0, 0, -1], "max_angle": 30}},
                      "approach": {"from_normals": True, "max_angle": 30}},
    }  # fmt: skip
    problem_file = tmp_path / "plate.yaml"
    problem_file.write_text(yaml.safe_dump(spec))
    _, job, stored = submitted(service, problem_file, "--population", "6", "--generations", "2")
    ws = stored["problem"]["workspace"]
    assert ws["file"] is None and ws["surface"]["faces"]["normal"] == [0, 0, -1]
    local = load_spec(problem_file).to_problem()
    assert job["n_targets"] == local.workspace.n_targets > 0
