"""The web form states the whole task, in headless Chromium against the real service: an
obstacle from an uploaded file with its own units and placement, a CSV's per-point approach
directions, and the surface faces (a normal cone and a box). Each test checks what the
preview draws (its canvas's counts and bounds) and what the service stored and builds for
the submitted job (the spec and the worker's Problem).

The service, the browser and the page are conftest.py's fixtures; the jobs are small and
only the last test, a user's whole session, waits for one to run."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import redis
import trimesh
from cad_files import corrupt, step_text
from web_support import OUTPUT, opened_job_id, require_browser, signed_in, watch_text

from api.local import Service
from worker import engine
from worker.store import JobStore

sync_api = require_browser()
expect = sync_api.expect
Page = sync_api.Page

pytestmark = pytest.mark.timeout(300)


def stored(service: Service, job_id: str) -> tuple[dict, object]:
    """The job's spec as the service stored it, and the Problem a worker builds from it."""
    store = JobStore(redis.Redis.from_url(service.redis.url))
    spec = store.job(job_id)["spec"]
    return spec, engine.job_problem(store, job_id, spec)


def small_job(page: Page) -> None:
    page.fill("#population", "4")
    page.fill("#generations", "1")


def box_stl(path: Path, extents, at=(0, 0, 0)) -> Path:
    trimesh.creation.box(extents=extents).apply_translation(at).export(path)
    return path


def test_an_obstacle_from_a_file_is_placed_drawn_and_sent(
    page: Page, service: Service, tmp_path: Path
) -> None:
    """An STL obstacle in mm: read, given its units and a move in its own row, drawn in the
    preview where it was placed, and sent by id with that placement; a refused second file
    keeps its row and everything typed, with the service's reason beside it."""
    part = box_stl(tmp_path / "part.stl", (12, 12, 12), (0, 45, 0))
    wall = box_stl(tmp_path / "wall.stl", (200, 100, 50))  # mm
    signed_in(page)
    page.fill("#ws-pitch", "3")
    page.fill("#name", "with a wall")
    page.set_input_files("#stl-file", str(part))
    view = page.locator("#ws-view")
    expect(page.locator("#ws-info")).to_have_attribute("data-targets", "64")
    expect(view).to_have_attribute("data-obstacles", "0")

    page.set_input_files("#obstacle-file", str(wall))
    row = page.locator('#obstacles-table tbody tr[data-obstacle="0"]')
    expect(row).to_have_attribute("data-kind", "file")
    expect(row).to_have_attribute("data-state", "placed")
    expect(row).to_contain_text("STL in cm")  # no units yet: read as cm, 2 m long
    expect(row).to_have_attribute("data-bounds", "[[-100,-50,-25],[100,50,25]]")
    expect(view).to_have_attribute("data-obstacles", "12")
    page.select_option("#obstacle-0-units", "mm")
    expect(row).to_contain_text("STL in mm")
    expect(row).to_have_attribute("data-bounds", "[[-10,-5,-2.5],[10,5,2.5]]")
    for k, v in enumerate(("-30", "20", "0")):
        page.fill(f"#obstacle-0-translation-{k}", v)
    page.fill("#obstacle-0-rotation-2", "90")
    # turned a quarter about z: 10 x 20 cm, then moved
    expect(row).to_have_attribute("data-bounds", "[[-35,10,-2.5],[-25,30,2.5]]")
    expect(view).to_have_attribute("data-obstacles", "12")
    page.fill("#obstacle-0-label", "wall")

    # a second file the service refuses: its row stays and says why; nothing else changes
    bad = tmp_path / "broken.stl"
    bad.write_bytes(corrupt("stl", trimesh.creation.box()))
    page.set_input_files("#obstacle-file", str(bad))
    second = page.locator('#obstacles-table tbody tr[data-obstacle="1"]')
    expect(second).to_have_attribute("data-state", "refused")
    error = page.locator('[data-error-for="obstacles.1"]')
    expect(error).to_contain_text("broken.stl: not an STL file")
    expect(view).to_have_attribute("data-obstacles", "12")
    assert page.input_value("#obstacle-0-label") == "wall"
    assert page.input_value("#obstacle-0-translation-0") == "-30"
    assert page.input_value("#name") == "with a wall"
    small_job(page)
    page.click("#submit-job")  # refused in the page: the second file was never read
    expect(error).to_contain_text("obstacle 2: broken.stl was not accepted (not an STL file")
    expect(page.locator("#job-view")).to_be_hidden()
    OUTPUT.mkdir(exist_ok=True)
    page.locator("#obstacles-table").screenshot(path=OUTPUT / "task-form-obstacles.png")
    second.locator('button[title="remove this obstacle"]').click()
    expect(page.locator("#obstacles-table tbody tr")).to_have_count(1)

    page.click("#submit-job")
    job_id = opened_job_id(page)
    spec, problem = stored(service, job_id)
    (obstacle,) = spec["problem"]["obstacles"]
    assert re.fullmatch(r"[0-9a-f]{32}", obstacle.pop("id"))
    assert obstacle["units"] == "mm" and obstacle["label"] == "wall"
    assert obstacle["translation"] == [-30, 20, 0] and obstacle["scale"] == 1
    # the worker's obstacle is the mesh the preview drew
    (built,) = problem.constraints.obstacles.items
    np.testing.assert_allclose(built.mesh.bounds, [[-35, 10, -2.5], [-25, 30, 2.5]], atol=1e-9)
    assert built.label == "wall"


def test_a_csvs_own_approach_directions_are_drawn_and_used(
    page: Page, service: Service, tmp_path: Path
) -> None:
    """A CSV of x,y,z,nx,ny,nz: the form says its points carry directions, the preview
    draws one arrow per point once a max angle is given, and the job approaches each
    point from its own direction (no uniform one is sent)."""
    rows = ["x,y,z,nx,ny,nz"]
    directions = []
    for i in range(12):
        d = (0, 0, -1) if i % 2 else (1, 0, 0)
        directions.append(d)
        rows.append(f"{i - 6},45,{i % 3},{d[0]},{d[1]},{d[2] * 3}")  # unnormalised is fine
    path = tmp_path / "holes.csv"
    path.write_text("\n".join(rows) + "\n")
    signed_in(page)
    page.set_input_files("#stl-file", str(path))
    info, view = page.locator("#ws-info"), page.locator("#ws-view")
    expect(info).to_have_attribute("data-targets", "12")
    expect(info).to_contain_text("12 targets with their own approach directions")
    expect(view).to_have_attribute("data-targets", "12")
    expect(view).to_have_attribute("data-arrows", "0")
    page.fill("#max_angle", "25")
    expect(view).to_have_attribute("data-arrows", "12")
    small_job(page)
    page.click("#submit-job")
    job_id = opened_job_id(page)
    spec, problem = stored(service, job_id)
    approach = spec["problem"]["workspace"]["approach"]
    assert approach == {"max_angle": 25.0, "direction": None, "from_normals": False}
    ap = problem.constraints.approach
    np.testing.assert_allclose(ap.directions, directions)
    assert ap.max_angle == 25


def test_the_surface_faces_take_a_cone_and_a_box(
    page: Page, service: Service, tmp_path: Path
) -> None:
    """Surface targets on a 20 cm cube: the normal cone keeps the top face only, a box keeps
    the half of it with x below 0, half a box is refused at the workspace, and the job samples
    the faces the preview showed."""
    cube = box_stl(tmp_path / "cube.stl", (20, 20, 20), (0, 45, 0))
    signed_in(page)
    info, view = page.locator("#ws-info"), page.locator("#ws-view")
    page.fill("#ws-surface-spacing", "2")
    page.set_input_files("#stl-file", str(cube))
    expect(info).to_contain_text("on the surface")
    whole = int(info.get_attribute("data-targets") or 0)
    assert 200 <= whole <= 400  # 2400 cm^2 at spacing 2 cm: about 0.53 per 4 cm^2
    for k, v in enumerate(("0", "0", "1")):
        page.fill(f"#ws-surface-normal-{k}", v)
    page.fill("#ws-surface-angle", "30")
    expect(info).not_to_have_attribute("data-targets", str(whole))
    top = int(info.get_attribute("data-targets") or 0)
    assert whole / 8 <= top <= whole / 4  # one face of six
    bounds = json.loads(info.get_attribute("data-bounds") or "null")
    assert bounds[0][2] == bounds[1][2] == pytest.approx(10)  # all on the top, z = 10
    page.fill("#ws-surface-box-min-0", "-11")
    page.fill("#ws-surface-box-min-1", "30")
    page.fill("#ws-surface-box-min-2", "5")
    expect(page.locator("#ws-error")).to_contain_text("give both corners")
    for k, v in enumerate(("0", "60", "15")):
        page.fill(f"#ws-surface-box-max-{k}", v)
    expect(info).not_to_have_attribute("data-targets", str(top))
    expect(page.locator("#ws-error")).to_be_empty()
    half = int(info.get_attribute("data-targets") or 0)
    assert top / 3 <= half <= 2 * top / 3
    bounds = json.loads(info.get_attribute("data-bounds") or "null")
    assert bounds[1][0] <= 0 and bounds[0][2] == pytest.approx(10)
    expect(view).to_have_attribute("data-targets", str(half))
    small_job(page)
    page.click("#submit-job")
    job_id = opened_job_id(page)
    spec, problem = stored(service, job_id)
    faces = spec["problem"]["workspace"]["surface"]["faces"]
    assert faces == {"normal": [0, 0, 1], "max_angle": 30, "box": [[-11, 30, 5], [0, 60, 15]]}
    assert problem.workspace.n_targets == half


def test_a_step_part_in_mm_with_an_obstacle_and_the_approach_from_its_normals(
    page: Page, service: Service, tmp_path: Path
) -> None:
    """A user's whole session: a STEP part dimensioned in mm is uploaded with the units left
    alone and the form says the unit the file states; units set by hand are refused next to
    the workspace (the file's own apply) and set back to the file's; an obstacle from a
    second file (an STL in mm) is placed beside it; the top face's targets are approached
    from their normals; the preview shows the obstacle and one arrow per target; the job is
    submitted and runs; cancelled, it shows its best so far, is resumed to the end, and its
    result is downloaded."""
    part = tmp_path / "bracket.step"
    part.write_text(step_text(trimesh.creation.box(extents=(120.0, 80.0, 40.0)), "mm"))
    clamp = box_stl(tmp_path / "clamp.stl", (30, 30, 100))  # mm
    signed_in(page)
    info, view = page.locator("#ws-info"), page.locator("#ws-view")
    page.fill("#name", "bracket top")
    page.fill("#ws-translation-1", "45")
    page.fill("#ws-surface-spacing", "1")
    page.set_input_files("#stl-file", str(part))
    expect(info).to_contain_text("STEP in mm (stated by the file)")
    expect(info).to_have_attribute("data-state", "ready")
    # the user sets the units anyway: refused with the reason, nothing typed is lost
    page.select_option("#ws-units", "mm")
    expect(info).to_have_attribute("data-state", "error")  # the preview's refusal
    expect(page.locator("#ws-error")).to_contain_text("states its own length unit")
    assert page.input_value("#name") == "bracket top"
    assert page.input_value("#ws-translation-1") == "45"
    assert page.input_value("#ws-surface-spacing") == "1"
    page.select_option("#ws-units", "")
    expect(info).to_contain_text("STEP in mm (stated by the file)")
    expect(info).to_have_attribute("data-state", "ready")
    whole = int(info.get_attribute("data-targets") or 0)
    # 12 x 8 x 4 cm: the file's millimetres, moved to y = 45 cm
    bounds = json.loads(info.get_attribute("data-bounds") or "null")
    np.testing.assert_allclose(bounds, [[-6, 41, -2], [6, 49, 2]], atol=1e-6)

    page.set_input_files("#obstacle-file", str(clamp))
    row = page.locator('#obstacles-table tbody tr[data-obstacle="0"]')
    expect(row).to_have_attribute("data-state", "placed")
    page.select_option("#obstacle-0-units", "mm")
    for k, v in enumerate(("-12", "45", "0")):
        page.fill(f"#obstacle-0-translation-{k}", v)
    expect(row).to_have_attribute("data-bounds", "[[-13.5,43.5,-5],[-10.5,46.5,5]]")
    page.fill("#obstacle-0-label", "clamp")

    for k, v in enumerate(("0", "0", "1")):
        page.fill(f"#ws-surface-normal-{k}", v)
    page.fill("#ws-surface-angle", "30")
    expect(info).not_to_have_attribute("data-targets", str(whole))
    top = int(info.get_attribute("data-targets") or 0)
    assert 35 <= top <= 70  # 96 cm^2 at spacing 1 cm
    bounds = json.loads(info.get_attribute("data-bounds") or "null")
    assert bounds[0][2] == bounds[1][2] == pytest.approx(2, abs=1e-6)  # the top face
    page.fill("#max_angle", "20")
    page.check("#approach-normals")
    expect(view).to_have_attribute("data-arrows", str(top))
    expect(view).to_have_attribute("data-obstacles", "12")
    expect(view).to_have_attribute("data-targets", str(top))
    OUTPUT.mkdir(exist_ok=True)
    page.locator("#new-job fieldset").first.screenshot(path=OUTPUT / "task-form-preview.png")

    page.fill("#population", "8")
    page.fill("#generations", "40")
    page.click("#submit-job")
    job_id = opened_job_id(page)
    watch_text(page, "#job-state")
    state = page.locator("#job-state")
    expect(state).to_have_text(re.compile("running|succeeded"), timeout=120_000)
    seen = page.evaluate("window.__seen")
    assert state.inner_text() == "running" or "running" in seen, seen
    spec, problem = stored(service, job_id)
    ws = spec["problem"]["workspace"]
    assert ws["approach"] == {"max_angle": 20.0, "direction": None, "from_normals": True}
    faces = ws["surface"]["faces"]
    assert (faces["normal"], faces["max_angle"], faces.get("box")) == ([0, 0, 1], 30, None)
    assert ws.get("units") is None
    assert [o["label"] for o in spec["problem"]["obstacles"]] == ["clamp"]
    assert problem.workspace.n_targets == top
    ap = problem.constraints.approach
    np.testing.assert_allclose(ap.directions, np.tile([0, 0, -1.0], (top, 1)), atol=1e-9)
    (built,) = problem.constraints.obstacles.items
    np.testing.assert_allclose(built.mesh.bounds, [[-13.5, 43.5, -5], [-10.5, 46.5, 5]])

    # the user watches it, cancels it, sees the best so far, resumes it and downloads it
    page.wait_for_function(
        "() => Number(document.querySelector('#gen-count').textContent) >= 1", timeout=120_000
    )
    page.click("#cancel-btn")
    expect(state).to_have_text("cancelled")
    expect(page.locator("#view3d")).to_be_visible(timeout=60_000)
    partial = result_json(page)
    k = partial["generations_done"]
    assert 1 <= k < 40 and partial["settings"]["generations"] == 40
    reached = sum(partial["view"]["reached"])
    expect(page.locator("#legend-reached")).to_have_text(str(reached))
    expect(page.locator("#resume-btn")).to_have_text("Resume")
    page.fill("#resume-gens", str(k + 2))
    page.click("#resume-btn")
    expect(page.locator("#job-id")).not_to_have_text(job_id)
    expect(state).to_have_text("succeeded", timeout=180_000)
    final = result_json(page)
    assert final["generations_done"] == k + 2 and final["history"][:k] == partial["history"]
    assert final["problem"]["name"] == "bracket top"
    expect(page.locator("#resume-btn")).to_have_text("Run longer")


def result_json(page: Page) -> dict:
    """result.json as the job view's download button saves it."""
    button = page.locator("#download-json")
    expect(button).to_be_enabled(timeout=60_000)
    with page.expect_download() as download:
        button.click()
    return json.loads(Path(download.value.path()).read_text())
