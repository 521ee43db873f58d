"""The web client (api/static) against the real local service, in headless Chromium.

The service, the browser and the page are conftest.py's fixtures (web_support.py the steps
the tests share). The finished job view is saved to tests/web/output/job-view.png for a
person to look at.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import httpx
import pytest
from web_support import (
    OUTPUT,
    TIMEOUT_MS,
    TOKEN,
    csp_violations,
    fill_job,
    non_background_pixels,
    opened_job_id,
    require_browser,
    result_of,
    sign_in,
    signed_in,
    watch_text,
)

from api.local import Service
from core.optim import ALGORITHMS, DEFAULT_ALGORITHM

sync_api = require_browser()
expect = sync_api.expect
Page = sync_api.Page

MOBILE_PLATFORM_TARGETS = 1758


def test_sign_in_refuses_a_bad_key_and_accepts_the_good_one(page: Page) -> None:
    expect(page.locator("#login")).to_be_visible()
    expect(page.locator("#app")).to_be_hidden()
    sign_in(page, "not-a-valid-key")
    expect(page.locator("#login-error")).to_be_visible()
    expect(page.locator("#login-error")).to_contain_text("API key refused")
    expect(page.locator("#app")).to_be_hidden()

    sign_in(page, TOKEN)
    expect(page.locator("#jobs-table")).to_be_visible()
    expect(page.locator("#login")).to_be_hidden()
    # the key lives in this tab's sessionStorage: a reload stays signed in
    assert page.evaluate("sessionStorage.getItem('crdesign.apiKey')") == TOKEN
    page.reload()
    expect(page.locator("#jobs-table")).to_be_visible()


def test_builtin_job_runs_live_to_a_drawn_design(page: Page, service: Service) -> None:
    signed_in(page)
    expect(page.locator("#alpha")).to_have_value("95")
    expect(page.locator("#base_tangent-1")).to_have_value("1")
    expect(page.locator("#joint-2-top")).to_have_value("[36, 60]")
    fill_job(page, population=8, generations=3, mode="fast")
    watch_text(page, "#gen-count")
    page.click("#submit-job")
    job_id = opened_job_id(page)
    # read at once, not retried: the heading counts the new row before the list refreshes
    rows = page.locator("#jobs-table tbody tr").count()
    assert rows >= 1 and page.locator("#jobs-count").inner_text() == f"({rows})"
    expect(page.locator("#gen-total")).to_have_text("3")

    expect(page.locator("#gen-count")).to_have_text("3")
    expect(page.locator("#plot")).to_have_attribute("data-points", "3")
    expect(page.locator("#job-state")).to_have_text("succeeded")
    expect(page.locator("#job-view")).to_have_attribute("data-transport", "stream")
    # nothing on the page still speaks of the job as it was before it succeeded
    expect(page.locator("#lengths-note")).to_be_empty()
    expect(page.locator("#form-status")).to_have_text(f"submitted job {job_id[:8]}")
    seen = [int(t) for t in page.evaluate("window.__seen") if t.strip().isdigit()]
    assert seen == sorted(seen) and seen[-1] == 3, seen
    assert len(set(seen)) >= 2, f"the generations did not arrive one by one: {seen}"
    print("#gen-count showed", seen)

    # the 3D view: every target of the workspace, coloured, and the robot's poses
    view = page.locator("#view3d")
    expect(view).to_have_attribute("data-targets", str(MOBILE_PLATFORM_TARGETS))
    poses = int(view.get_attribute("data-poses") or 0)
    assert poses >= 1
    reached = int(view.get_attribute("data-reached") or 0)
    assert 0 < reached <= MOBILE_PLATFORM_TARGETS
    assert non_background_pixels(page, "#view3d") > 500
    assert non_background_pixels(page, "#plot") > 500
    expect(page.locator("#lengths-table tbody tr")).to_have_count(7)
    # names and bounds come from the job itself (JobPublic.variables), not from the form
    expect(page.locator("#lengths-table tbody tr").first).to_contain_text("l_b1")
    expect(page.locator("#lengths-table tbody tr").first).to_contain_text("[4, 30]")
    expect(page.locator("#best-objective")).to_contain_text(" cm")
    rows = page.locator("#jobs-table tbody tr").count()
    expect(page.locator("#jobs-count")).to_have_text(f"({rows})")
    # the choices are the service's (GET /v1/meta), its default selected
    assert page.locator("#algorithm option").all_inner_texts() == list(ALGORITHMS)
    assert page.locator("#algorithm").input_value() == DEFAULT_ALGORITHM
    assert page.locator("#objective option").all_inner_texts() == [
        "total_length (cm)", "total_min_torque (N m)"
    ]  # fmt: skip

    # the same numbers as the API's result
    result = result_of(service, job_id)
    assert result["view"]["reached"].count(1) == reached
    assert len(result["view"]["poses"]) == poses

    # the finished job view, for a person to look at
    OUTPUT.mkdir(exist_ok=True)
    shot = OUTPUT / "job-view.png"
    page.locator("#job-view").scroll_into_view_if_needed()
    page.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 10_000

    # dragging and zooming redraw the view (and keep it drawn)
    box = view.bounding_box()
    assert box is not None
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    before = view.screenshot()
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 120, cy + 40, steps=5)
    page.mouse.up()
    page.mouse.wheel(0, -300)
    page.wait_for_timeout(200)
    assert view.screenshot() != before
    page.click("#proj-toggle")
    expect(page.locator("#proj-toggle")).to_have_text("Perspective")
    page.click("#view-reset")

    # the job list shows it, finished, with its progress
    row = page.locator(f'#jobs-table tbody tr[data-job-id="{job_id}"]')
    expect(row).to_contain_text("succeeded")
    expect(row).to_contain_text("gen 3/3")
    expect(row).to_contain_text("24/24 evals")

    # downloads: result.json from the API, history.csv built in the page
    with page.expect_download() as dl:
        page.click("#download-csv")
    csv_text = Path(dl.value.path()).read_text()
    lines = csv_text.strip().splitlines()
    assert lines[0].startswith("generation,best_objective,best_reachability,")
    assert lines[0].rstrip().endswith("best_l_t3")
    assert len(lines) == 4
    with page.expect_download() as dl:
        page.click("#download-json")
    assert dl.value.suggested_filename == "result.json"
    assert '"view"' in Path(dl.value.path()).read_text()
    # the design handed on: its motor sizing on the page, the pose table and the robot as CAD
    sizing = page.locator("#sizing-table tbody tr")
    expect(sizing).to_have_count(3)
    expect(sizing.first).to_contain_text("joint 1")
    with page.expect_download() as dl:
        page.click("#download-poses")
    assert dl.value.suggested_filename == f"job-{job_id}-poses.csv"
    poses = Path(dl.value.path()).read_text().splitlines()
    assert (
        poses[0].startswith("id,x,y,z,reached,kappa_1")
        and len(poses) == 1 + MOBILE_PLATFORM_TARGETS
    )
    with page.expect_download() as dl:
        page.click("#download-stl")
    assert dl.value.suggested_filename == "mobile_platform-home.stl"
    assert Path(dl.value.path()).stat().st_size > 10_000

    # a fresh tab opens the job from the list, replaying the finished job
    page.reload()
    page.evaluate("history.replaceState(null, '', '/')")
    page.reload()
    expect(page.locator("#jobs-table")).to_be_visible()
    expect(page.locator("#job-view")).to_be_hidden()
    row.click()
    expect(page.locator("#gen-count")).to_have_text("3")
    expect(page.locator("#view3d")).to_have_attribute("data-targets", str(MOBILE_PLATFORM_TARGETS))


def test_the_3d_view_of_5000_targets_redraws_only_when_needed(page: Page) -> None:
    got = page.evaluate(
        """async () => {
            const { View3D } = await import("/static/js/view3d.js");
            const frame = () => new Promise(r => requestAnimationFrame(() => r()));
            const c = document.createElement("canvas");
            c.style.cssText = "width: 900px; height: 600px; display: block";
            document.body.append(c);
            const v = new View3D(c);
            let draws = 0;
            v.onDraw = () => draws++;
            const targets = [], reached = [];
            for (let i = 0; i < 5000; i++) {
                targets.push([i % 20, Math.floor(i / 20) % 25, Math.floor(i / 500)]);
                reached.push(i % 7 ? 1 : 0);
            }
            const poses = [{points: [[0, 0, -5], [5, 5, 0], [10, 10, 5]], joints: [[0, 0, -5]]}];
            v.setView({targets, reached, base: [0, 0, -5], poses});
            await frame(); await frame();
            const first = draws;
            await frame(); await frame(); await frame();
            const idle = draws - first;  // nothing changed: no redraw
            const ctx = c.getContext("2d");
            const n = 30, t0 = performance.now();
            for (let k = 0; k < n; k++) {
                v.yaw += 0.05;
                v.draw();
                ctx.getImageData(0, 0, 1, 1);  // make the raster happen now
            }
            const ms = (performance.now() - t0) / n;
            draws = 0;
            for (let k = 0; k < 50; k++) v.request();  // many changes in one frame
            await frame(); await frame();
            return {ms, idle, first, coalesced: draws, targets: c.dataset.targets,
                    reached: c.dataset.reached};
        }"""
    )
    assert got["targets"] == "5000" and got["reached"] == str(5000 - len(range(0, 5000, 7)))
    assert got["first"] >= 1 and got["idle"] == 0, got
    assert got["coalesced"] == 1, got
    # a figure, not an assertion: the machine running the suite is shared and its load varies
    print(f"3D view: {got['ms']:.1f} ms per frame of 5000 targets")


def test_polling_takes_over_when_the_event_stream_fails(page: Page) -> None:
    page.route(re.compile(r".*/v1/jobs/[^/]+/events.*"), lambda route: route.abort())
    signed_in(page)
    fill_job(page, population=8, generations=3, mode="fast")
    page.click("#submit-job")
    opened_job_id(page)
    expect(page.locator("#job-state")).to_have_text("succeeded")
    expect(page.locator("#job-view")).to_have_attribute("data-transport", "polling")
    expect(page.locator("#stream-status")).to_contain_text("polling")
    expect(page.locator("#gen-count")).to_have_text("3")
    expect(page.locator("#plot")).to_have_attribute("data-points", "3")
    expect(page.locator("#view3d")).to_have_attribute("data-targets", str(MOBILE_PLATFORM_TARGETS))


def test_stl_upload_shows_its_targets(page: Page, tmp_path: Path) -> None:
    import trimesh

    box = tmp_path / "box.stl"
    trimesh.creation.box(extents=(30, 30, 30)).export(box)
    signed_in(page)
    page.fill("#ws-pitch", "3")
    page.set_input_files("#stl-file", str(box))
    info = page.locator("#ws-info")
    expect(info).to_contain_text("1000 targets")
    expect(info).to_have_attribute("data-targets", "1000")
    expect(info).to_contain_text("1 body")
    expect(info).to_contain_text("[-13.5, -13.5, -13.5]")
    expect(page.locator("#ws-source")).to_have_value("__upload__")
    expect(page.locator('[data-error-for="workspace"]')).to_be_empty()

    # a job on the uploaded workspace (the robot stays as pre-filled)
    page.fill("#population", "6")
    page.fill("#generations", "2")
    page.click("#submit-job")
    opened_job_id(page)
    expect(page.locator("#gen-total")).to_have_text("2")
    expect(page.locator("#job-state")).to_have_text("succeeded")
    expect(page.locator("#gen-count")).to_have_text("2")


def test_a_bad_stl_shows_the_servers_message(page: Page, tmp_path: Path) -> None:
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00\x17garbage, not a mesh\xff" * 20)
    signed_in(page)
    page.set_input_files("#stl-file", str(junk))
    err = page.locator('[data-error-for="workspace"]')
    expect(err).to_contain_text("not an STL file")
    expect(page.locator("#ws-info")).not_to_contain_text("targets")


def test_a_refused_upload_is_never_submitted_as_a_built_in(
    page: Page, service: Service, tmp_path: Path
) -> None:
    """A part the service refuses keeps the form on that part (it used to fall back to the
    built-in problem while the file name stayed on screen, and Submit ran that problem):
    Submit sends nothing until the file is read, a changed pitch reads it again, and the job
    then runs on the part."""
    import trimesh

    box = tmp_path / "bracket.stl"
    trimesh.creation.box(extents=(30, 30, 30)).export(box)
    signed_in(page)
    posted: list[dict] = []

    def on_request(r) -> None:
        if r.method == "POST" and r.url.endswith("/v1/jobs"):
            posted.append(r.post_data_json)

    page.on("request", on_request)
    expect(page.locator("#ws-units")).to_be_visible()  # set before the file is chosen
    # the units, formats and default pitch are the service's (GET /v1/meta)
    units = page.locator("#ws-units option")
    expect(units).to_have_text(["cm (a STEP file: its own)", "mm", "cm", "m", "in"])
    expect(page.locator("#ws-formats")).to_have_text(
        "A watertight mesh (STL, OBJ, PLY, OFF, GLB or STEP) or a CSV point file (x,y,z)"
    )
    expect(page.locator("#ws-pitch")).to_have_value("3")
    expect(page.locator("#ws-source")).to_have_value("mobile_platform")
    page.fill("#ws-pitch", "0.5")  # 216,000 targets, over the service's 50,000
    page.set_input_files("#stl-file", str(box))
    at_workspace = page.locator('[data-error-for="workspace"]')
    expect(at_workspace).to_contain_text("exceed the limit of 50000")
    info = page.locator("#ws-info")
    expect(info).to_have_attribute("data-state", "refused")
    expect(info).to_contain_text("bracket.stl was refused")
    expect(page.locator("#ws-source")).to_have_value("__upload__")
    expect(page.locator("#ws-source option:checked")).to_have_text("not read: bracket.stl")
    expect(page.locator("#name")).to_have_value("bracket")
    page.fill("#population", "6")
    page.fill("#generations", "2")
    page.click("#submit-job")
    expect(at_workspace).to_have_text("bracket.stl was not accepted: fix it or choose another file")
    expect(page.locator("#job-view")).to_be_hidden()
    assert posted == []

    # a coarser pitch reads the same file again, and the job runs on the part
    page.fill("#ws-pitch", "3")
    expect(info).to_have_attribute("data-targets", "1000")
    expect(page.locator("#ws-source option:checked")).to_have_text("uploaded: bracket.stl")
    expect(at_workspace).to_be_empty()
    page.click("#submit-job")
    opened_job_id(page)
    assert len(posted) == 1
    workspace = posted[0]["problem"]["workspace"]
    assert "builtin" not in workspace
    assert workspace["pitch"] == 3
    assert re.fullmatch(r"[0-9a-f]{32}", workspace["id"])
    assert posted[0]["problem"]["name"] == "bracket"
    expect(page.locator("#job-state")).to_have_text("succeeded")

    # choosing a built-in by hand leaves no unread file on screen
    plate = tmp_path / "plate.stl"
    trimesh.creation.box(extents=(40, 40, 4)).export(plate)
    page.fill("#ws-pitch", "0.1")
    page.set_input_files("#stl-file", str(plate))
    expect(info).to_have_attribute("data-state", "refused")
    expect(page.locator("#ws-source option:checked")).to_have_text("not read: plate.stl")
    page.select_option("#ws-source", "mobile_platform")
    assert page.eval_on_selector("#stl-file", "el => el.files.length") == 0


def test_a_previews_errors_appear_at_the_fields_they_are_about(page: Page, tmp_path) -> None:
    """The preview of an upload sends the robot too: what it refuses about the robot shows
    at the robot's field, what it refuses about the placement at the workspace."""
    import trimesh

    box = tmp_path / "box.stl"
    trimesh.creation.box(extents=(30, 30, 30)).export(box)
    signed_in(page)
    page.set_input_files("#stl-file", str(box))
    info = page.locator("#ws-info")
    expect(info).to_have_attribute("data-targets", "1000")
    at_workspace = page.locator('[data-error-for="workspace"]')
    # a joint's free length with its bounds the wrong way round
    page.fill("#joint-0-base", "[30, 4]")
    at_joint = page.locator('[data-error-for="joints.0.base"]')
    expect(at_joint).to_have_text("lower bound 30 > upper bound 4")
    expect(page.locator("#joint-0-base")).to_have_class(re.compile(r"\binvalid\b"))
    expect(info).to_have_attribute("data-state", "error")
    expect(at_workspace).to_be_empty()
    page.fill("#joint-0-base", "[4, 30]")
    expect(info).to_have_attribute("data-state", "ready")
    expect(at_joint).to_be_empty()
    # a base tangent of zero length
    page.fill("#base_tangent-1", "0")
    at_tangent = page.locator('[data-error-for="base_tangent"]')
    expect(at_tangent).to_have_text("must be a non-zero vector (length >= 1e-6)")
    expect(page.locator("#base_tangent-1")).to_have_class(re.compile(r"\binvalid\b"))
    expect(at_workspace).to_be_empty()
    page.fill("#base_tangent-1", "1")
    expect(at_tangent).to_be_empty()
    # the placement's own errors stay at the workspace
    page.fill("#ws-scale", "0")
    expect(at_workspace).to_have_text("Input should be greater than or equal to 0.000001")
    expect(at_tangent).to_be_empty()


def test_a_422_appears_next_to_the_field_it_names(page: Page) -> None:
    signed_in(page)
    fill_job(page, population=8, generations=3, mode="fast")
    page.fill("#alpha", "0")
    page.click("#submit-job")
    err = page.locator('[data-error-for="alpha"]')
    expect(err).to_contain_text("greater than 0")
    expect(page.locator("#alpha")).to_have_class(re.compile(r"\binvalid\b"))
    expect(page.locator("#job-view")).to_be_hidden()

    # a plain {"detail": "..."} that mentions a field goes next to it too
    page.fill("#alpha", "95")
    page.fill("#population", "500")  # over CRDESIGN_MAX_POPULATION=200
    page.click("#submit-job")
    expect(page.locator('[data-error-for="population"]')).to_contain_text("exceeds the limit")
    expect(err).to_be_empty()

    # a free length with its bounds the wrong way round, next to that joint's cell
    page.fill("#population", "8")
    page.fill("#joint-0-base", "[30, 4]")
    page.click("#submit-job")
    expect(page.locator('[data-error-for="joints.0.base"]')).to_contain_text("lower bound")
    expect(page.locator("#job-view")).to_be_hidden()


def test_cancel_stops_a_running_job(page: Page, service: Service) -> None:
    """The page's cancel stops the job on the server: once nothing of it is leased or
    pending (waited for, not slept on), it is cancelled short of its 360 evaluations, and
    the page shows no more generations than the server ran."""
    from worker.store import JobStore

    signed_in(page)
    fill_job(page, population=12, generations=30, mode="paper")
    page.click("#submit-job")
    job_id = opened_job_id(page)
    expect(page.locator("#gen-total")).to_have_text("30")
    expect(page.locator("#job-state")).to_have_text(re.compile("queued|running"))
    # no result yet: the plot only
    expect(page.locator("#view3d")).to_be_hidden()
    expect(page.locator("#view-note")).to_contain_text("when the job has succeeded")
    page.click("#cancel-btn")
    expect(page.locator("#job-state")).to_have_text("cancelled")
    expect(page.locator("#cancel-btn")).to_be_disabled()
    row = page.locator(f'#jobs-table tbody tr[data-job-id="{job_id}"]')
    expect(row).to_contain_text("cancelled")
    # its best so far, certified, or why there is none (cancelled in its first generation)
    said = page.locator("#view-note, #lengths-note").filter(has_text="cancelled")
    expect(said).to_have_count(1)
    store = JobStore.from_url(service.redis.url)
    deadline = time.monotonic() + TIMEOUT_MS / 1000
    while any(ls["jid"] == job_id for ls in store.leases().values()) or store.pending(job_id):
        assert time.monotonic() < deadline, "the cancelled job still has work in flight"
        time.sleep(0.05)
    r = httpx.get(f"{service.url}/v1/jobs/{job_id}", timeout=TIMEOUT_MS / 1000,
                  headers={"Authorization": f"Bearer {TOKEN}"})  # fmt: skip
    job = r.json()
    assert job["state"] == "cancelled", job
    assert job["evaluations_done"] < 12 * 30 and job["generation"] < 30, job
    assert int(page.locator("#gen-count").inner_text()) <= job["generation"]


def test_a_cancelled_job_shows_its_best_so_far_and_resumes_then_runs_longer(
    page: Page, service: Service
) -> None:
    """Cancelled after two generations, the page shows the certified best so far (3D view,
    lengths, downloads); Resume opens a new job that goes on to the run's generations and
    ends as the server's result says; Run longer offers more generations of that one."""
    signed_in(page)
    fill_job(page, population=8, generations=40, mode="fast")
    page.click("#submit-job")
    job_id = opened_job_id(page)
    expect(page.locator("#resume-box")).to_be_hidden()
    two = "() => Number(document.querySelector('#gen-count').textContent) >= 2"
    page.wait_for_function(two, timeout=TIMEOUT_MS)
    page.click("#cancel-btn")
    expect(page.locator("#job-state")).to_have_text("cancelled")
    note = page.locator("#lengths-note")
    expect(note).to_contain_text("best so far, certified: cancelled after", timeout=TIMEOUT_MS)
    partial = result_of(service, job_id)
    k = partial["generations_done"]
    expect(note).to_have_text(f"(best so far, certified: cancelled after {k} of 40 generations)")
    expect(page.locator("#view3d")).to_be_visible()
    expect(page.locator("#legend-reached")).to_have_text(str(sum(partial["view"]["reached"])))
    expect(page.locator("#lengths-table tbody tr")).to_have_count(len(partial["best"]["x"]))
    for sel in ("#download-json", "#download-report", "#download-poses", "#download-stl"):
        expect(page.locator(sel)).to_be_enabled()
    expect(page.locator("#resume-btn")).to_have_text("Resume")
    expect(page.locator("#resume-gens")).to_have_value("40")
    # resumed to fewer generations: ends sooner, at the 40-generation run's generation 12
    page.fill("#resume-gens", "12")
    page.click("#resume-btn")
    expect(page.locator("#job-id")).not_to_have_text(job_id)
    resumed_id = page.locator("#job-id").inner_text()
    expect(page.locator("#gen-total")).to_have_text("12")
    expect(page.locator("#job-state")).to_have_text("succeeded", timeout=3 * TIMEOUT_MS)
    final = result_of(service, resumed_id)
    assert final["history"][:k] == partial["history"]
    assert final["generations_done"] == 12
    expect(page.locator("#best-objective")).to_contain_text(shown(final["best"]["objective"]))
    expect(page.locator("#lengths-note")).to_have_text("")
    expect(page.locator("#resume-btn")).to_have_text("Run longer")
    expect(page.locator("#resume-gens")).to_have_value("18")
    row = page.locator(f'#jobs-table tbody tr[data-job-id="{resumed_id}"]')
    expect(row).to_contain_text("succeeded")


def test_the_3d_view_draws_obstacles_and_approach_arrows(page: Page) -> None:
    """A view with an obstacle (a box's 12 triangles) and oriented targets draws both: the
    obstacle's grey fill and one purple arrow per target show on the canvas."""
    got = page.evaluate(
        """async () => {
            const { View3D } = await import("/static/js/view3d.js");
            const frame = () => new Promise(r => requestAnimationFrame(() => r()));
            const c = document.createElement("canvas");
            c.style.cssText = "width: 600px; height: 400px; display: block";
            document.body.append(c);
            const v = new View3D(c);
            const targets = [[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0]];
            const box = {label: "crate", vertices: [[2,2,-3],[8,2,-3],[8,8,-3],[2,8,-3],
                         [2,2,3],[8,2,3],[8,8,3],[2,8,3]],
                         faces: [[0,1,2],[0,2,3],[4,5,6],[4,6,7],[0,1,5],[0,5,4],
                                 [1,2,6],[1,6,5],[2,3,7],[2,7,6],[3,0,4],[3,4,7]]};
            const view = {targets, reached: [1, 1, 0, 1], base: [5, 5, -10], poses: [],
                          obstacles: [box], directions: targets.map(() => [0, 0, 1])};
            const count = (ctx, test) => {
                const d = ctx.getImageData(0, 0, c.width, c.height).data;
                let k = 0;
                for (let i = 0; i < d.length; i += 4) if (test(d[i], d[i + 1], d[i + 2])) k++;
                return k;
            };
            const purple = (r, g, b) => r > 150 && b > 200 && g < 160;
            v.setView(view);
            await frame(); await frame();
            const ctx = c.getContext("2d");
            const drawn = {obstacles: c.dataset.obstacles, arrows: c.dataset.arrows,
                           purple: count(ctx, purple)};
            v.setView({...view, directions: null, obstacles: []});
            await frame(); await frame();
            return {...drawn, after: count(ctx, purple), cleared: c.dataset.obstacles};
        }"""
    )
    assert got["obstacles"] == "12" and got["arrows"] == "4", got
    assert got["purple"] > 40 and got["after"] == 0, got
    assert got["cleared"] == "0", got


def test_a_job_with_an_obstacle_from_the_form(page: Page, service: Service) -> None:
    """through_hatch from the form: its bulkhead is shown as a constraint, the clearance
    field is sent with the job, and the job view draws the bulkhead; a clearance on a
    problem without obstacles is refused next to its field."""
    signed_in(page)
    page.select_option("#ws-source", "through_hatch")
    expect(page.locator("#constraints-info")).to_have_text("obstacle bulkhead")
    expect(page.locator("#clearance")).to_have_value("1.5")
    page.fill("#clearance", "1.25")
    page.fill("#population", "4")
    page.fill("#generations", "1")
    page.click("#submit-job")
    job_id = opened_job_id(page)
    # the worker may compile the constrained kernels first
    expect(page.locator("#job-state")).to_have_text("succeeded", timeout=600_000)
    expect(page.locator("#view3d")).to_have_attribute("data-obstacles", "48")
    assert result_of(service, job_id)["problem"]["constraints"]["clearance"] == 1.25
    page.select_option("#ws-source", "mobile_platform")
    expect(page.locator("#constraints-info")).to_have_text("none")
    page.fill("#clearance", "2")
    page.click("#submit-job")
    expect(page.locator('[data-error-for="clearance"]')).to_contain_text("needs obstacles")


def test_the_form_states_an_approach_direction_and_box_obstacles(
    page: Page, service: Service, tmp_path: Path
) -> None:
    """The task is stated on the form: an approach direction with its angle and a box
    obstacle, both drawn in the upload's preview and sent with the job; an angle without
    a direction is refused at the approach's own field."""
    import trimesh

    part = tmp_path / "part.stl"
    trimesh.creation.box(extents=(12, 12, 12)).apply_translation((0, 45, 0)).export(part)
    signed_in(page)
    page.fill("#ws-pitch", "3")
    page.set_input_files("#stl-file", str(part))
    view = page.locator("#ws-view")
    expect(page.locator("#ws-info")).to_have_attribute("data-targets", "64")
    expect(view).to_have_attribute("data-arrows", "0")
    expect(view).to_have_attribute("data-obstacles", "0")

    # an angle with no direction: the server's 422 shows at the approach
    page.fill("#max_angle", "30")
    page.fill("#population", "4")
    page.fill("#generations", "1")
    page.click("#submit-job")
    expect(page.locator('[data-error-for="approach"]')).to_contain_text("direction")
    expect(page.locator("#job-view")).to_be_hidden()

    for k, v in enumerate(("0", "1", "0")):
        page.fill(f"#approach-{k}", v)
    expect(view).to_have_attribute("data-arrows", "64")
    page.click("#add-obstacle")
    for corner, xyz in (("min", (-30, 20, -5)), ("max", (-25, 25, 5))):
        for k, v in enumerate(xyz):
            page.fill(f"#obstacle-0-{corner}-{k}", str(v))
    page.fill("#obstacle-0-label", "post")
    expect(view).to_have_attribute("data-obstacles", "12")
    posted: list[dict] = []
    page.on("request", lambda r: posted.append(r.post_data_json)
            if r.method == "POST" and r.url.endswith("/v1/jobs") else None)  # fmt: skip
    page.click("#submit-job")
    opened_job_id(page)
    problem = posted[0]["problem"]
    assert problem["workspace"]["approach"] == {"max_angle": 30, "direction": [0, 1, 0]}
    assert problem["obstacles"] == [{"box": {"min": [-30, 20, -5], "max": [-25, 25, 5]},
                                     "label": "post"}]  # fmt: skip
    expect(page.locator("#job-state")).to_have_text("succeeded", timeout=600_000)
    expect(page.locator("#view3d")).to_have_attribute("data-obstacles", "12")
    # the row's x removes the obstacle from the form and the preview
    page.click('#obstacles-table tbody tr button[title="remove this obstacle"]')
    expect(page.locator("#obstacles-table tbody tr")).to_have_count(0)
    expect(view).to_have_attribute("data-obstacles", "0")


def test_a_part_in_mm_is_placed_previewed_and_run_where_it_was_shown(page: Page, tmp_path):
    import trimesh
    from cad_files import obj_text

    part = trimesh.creation.box(extents=(40, 30, 20))  # mm
    path = tmp_path / "part.obj"
    path.write_bytes(obj_text(part.vertices, part.faces))
    signed_in(page)
    info, view = page.locator("#ws-info"), page.locator("#ws-view")
    page.fill("#ws-pitch", "1")
    page.set_input_files("#stl-file", str(path))
    # read in cm: 40 x 30 x 20 cm, 24000 targets
    expect(info).to_have_attribute("data-targets", "24000")
    expect(info).to_contain_text("OBJ in cm")
    expect(info).to_have_attribute("data-bounds", "[[-19.5,-14.5,-9.5],[19.5,14.5,9.5]]")
    expect(view).to_be_visible()
    expect(view).to_have_attribute("data-targets", "4000")  # the preview's sample
    # in mm the preview shrinks to 4 x 3 x 2 cm; moved up by 40 cm it follows
    page.select_option("#ws-units", "mm")
    expect(info).to_have_attribute("data-targets", "24")
    expect(info).to_contain_text("OBJ in mm")
    expect(info).to_have_attribute("data-bounds", "[[-1.5,-1,-0.5],[1.5,1,0.5]]")
    page.fill("#ws-translation-2", "40")
    moved = "[[-1.5,-1,39.5],[1.5,1,40.5]]"
    expect(info).to_have_attribute("data-bounds", moved)
    expect(info).to_have_attribute("data-centroid", "[0,0,40]")
    expect(view).to_have_attribute("data-bounds", moved)
    expect(view).to_have_attribute("data-targets", "24")
    expect(page.locator("#ws-warnings")).to_be_hidden()
    # out of the robot's reach: the preview says so in words, and comes back
    page.fill("#ws-translation-2", "2000")
    expect(page.locator("#ws-warnings")).to_contain_text("no target can be reached")
    page.fill("#ws-translation-2", "40")
    expect(info).to_have_attribute("data-bounds", moved)
    expect(page.locator("#ws-warnings")).to_be_hidden()
    OUTPUT.mkdir(exist_ok=True)
    page.locator("#new-job fieldset").first.screenshot(path=OUTPUT / "workspace-preview.png")

    page.fill("#population", "6")
    page.fill("#generations", "2")
    page.click("#submit-job")
    opened_job_id(page)
    expect(page.locator("#job-state")).to_have_text("succeeded", timeout=600_000)
    # the job view draws the workspace where the preview showed it
    job_view = page.locator("#view3d")
    expect(job_view).to_have_attribute("data-targets", "24")
    expect(job_view).to_have_attribute("data-bounds", moved)
    expect(job_view).to_have_attribute("data-centroid", "[0,0,40]")


@pytest.mark.parametrize("path, ready", [
    ("/docs", ".swagger-ui .opblock-tag"),  # Swagger UI drew the operations
    ("/redoc", 'role=menuitem[name="jobs"]'),  # ReDoc drew its menu
])  # fmt: skip
def test_the_api_docs_render_offline(browser, service: Service, path: str, ready: str) -> None:
    """/docs and /redoc load everything from this service (any other host is cut off)
    and render under their Content-Security-Policy."""
    context = browser.new_context()
    elsewhere: list[str] = []

    def only_here(route) -> None:
        if route.request.url.startswith(service.url):
            route.continue_()
        else:
            elsewhere.append(route.request.url)
            route.abort()

    context.route("**/*", only_here)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    blocked = csp_violations(pg)
    pg.set_default_timeout(TIMEOUT_MS)
    pg.goto(service.url + path)
    expect(pg.locator(ready).first).to_be_visible()
    expect(pg.get_by_text("crdesign").first).to_be_visible()
    context.close()
    # ReDoc's bundle shows its maker's logo from its own CDN: the policy refuses that image,
    # and nothing else
    blocked = [b for b in blocked if "redoc.ly/redoc/logo-mini.svg" not in b]
    assert not elsewhere and not errors and not blocked, (elsewhere, errors, blocked)


def shown(value: float, unit: str = "", digits: int = 4) -> str:
    """A number as the page's fmt() shows it (4 significant digits), with its unit."""
    return f"{float(f'{value:.{digits}g}'):g}" + (f" {unit}" if unit else "")


def test_a_joint_count_range_from_the_form_shows_one_row_per_count(
    page: Page, service: Service
) -> None:
    """2 to 3 joints of the first row's joint (its top on the last joint): a range job whose
    table shows each count's best as its own job has it, the overall best marked, each count
    opening its own job."""
    signed_in(page)
    fill_job(page, population=6, generations=2, mode="fast")
    page.fill("#joint-0-top", "[36, 60]")
    page.fill("#count-lo", "2")
    page.fill("#count-hi", "3")
    page.click("#submit-job")
    job_id = opened_job_id(page)
    expect(page.locator("#counts-view")).to_be_visible()
    rows = page.locator("#counts-table tbody tr")
    expect(rows).to_have_count(2)
    expect(page.locator("#job-state")).to_have_text("succeeded")
    expect(page.locator("#counts-note")).to_have_text("2 of 2 counts ended")
    summary = result_of(service, job_id)
    assert summary["joint_counts"] == [2, 3]
    best = summary["best"]
    for i, row in enumerate(summary["by_joints"]):
        tr = rows.nth(i)
        b = row["best"]
        mark = " ★" if row["joints"] == best["joints"] else ""
        expect(tr.locator("td").nth(0)).to_have_text(f"{row['joints']}{mark}")
        expect(tr.locator("td").nth(1)).to_have_text("succeeded")
        expect(tr.locator("td").nth(2)).to_have_text(shown(b["objective"], "cm") if b else "–")
        expect(tr.locator("td").nth(3)).to_have_text(
            f"{100 * b['reachability']:.1f} %" if b else "–"
        )
    expect(page.locator("#best-objective")).to_have_text(shown(best["objective"], "cm"))
    # the 3-joint row opens that count's own job, an ordinary one with its 3D view
    rows.nth(1).locator("button.open-count").click()
    child = summary["by_joints"][1]["job"]
    expect(page.locator("#job-id")).to_have_text(child)
    expect(page.locator("#job-state")).to_have_text("succeeded")
    expect(page.locator("#counts-view")).to_be_hidden()
    expect(page.locator("#lengths-table tbody tr")).to_have_count(7)  # 3 joints: 7 lengths


def test_a_front_from_the_form_is_drawn_and_tabled(page: Page, service: Service) -> None:
    """objectives total_length,reach down to 80 %: the front's designs in a table and an SVG
    scatter, as the API's result has them, its knee ringed and shown first; a picked point
    shows its lengths and its design in the 3D view."""
    signed_in(page)
    fill_job(page, population=8, generations=3, mode="fast")
    page.fill("#alpha", "80")
    page.fill("#objectives", "total_length, reach")
    # every drawing of the scatter (each record keeps the value it replaced)
    page.evaluate("""() => {
      window.__points = [];
      const el = document.querySelector("#front-plot");
      new MutationObserver((records) => {
        for (const r of records) window.__points.push(r.oldValue);
      }).observe(el, { attributeFilter: ["data-points"], attributeOldValue: true });
    }""")
    page.click("#submit-job")
    job_id = opened_job_id(page)
    expect(page.locator("#front-view")).to_be_visible()
    expect(page.locator("#job-state")).to_have_text("succeeded")
    result = result_of(service, job_id)
    front = result["front"]
    assert len(front) >= 2
    # drawn as it grew, once per generation's event, then as the certified result
    expect(page.locator("#front-plot")).to_have_attribute("data-points", str(len(front)))
    # the values set: each record's replaced value is the one set before it; the first
    # set is the job view's reset to 0 when it opened
    drawn = [*page.evaluate("window.__points")[2:], str(len(front))]
    sizes = [str(h["front_size"]) for h in result["history"]]
    assert drawn == [*sizes, str(len(front))], drawn
    expect(page.locator("#front-plot")).to_have_attribute("data-points", str(len(front)))
    expect(page.locator("#front-plot circle.front-point")).to_have_count(len(front))
    rows = page.locator("#front-table tbody tr")
    expect(rows).to_have_count(len(front))
    expect(page.locator("#front-table thead th").nth(1)).to_have_text("total_length (cm, min)")
    expect(page.locator("#front-table thead th").nth(2)).to_have_text("reach (%, max)")
    for i, pt in enumerate(front):
        cells = rows.nth(i).locator("td")
        expect(cells.nth(1)).to_have_text(shown(pt["objectives"]["total_length"], digits=5))
        expect(cells.nth(2)).to_have_text(shown(pt["objectives"]["reach"], digits=5))
        expect(cells.nth(3)).to_have_text(f"{100 * pt['reachability']:.1f} %")
    expect(page.locator("#front-note")).to_contain_text(
        f"{len(front)} non-dominated feasible designs · total_length vs reach · reachability ≥ 80 %"
    )
    # the certified front's knee is ringed and picked first: its design in the 3D view
    knee = result["knee"]
    expect(page.locator("#front-note")).to_contain_text(
        f"· hypervolume {shown(result['hypervolume'], digits=5)}"
    )
    expect(page.locator("#front-plot circle.front-knee")).to_have_count(1)
    expect(page.locator("#resume-btn")).to_have_text("Run longer")  # a front runs on too
    expect(page.locator("#resume-gens")).to_have_value(str(3 + 5))
    expect(rows.nth(knee)).to_have_class(re.compile("selected"))
    view = page.locator("#view3d")
    expect(view).to_be_visible()
    expect(view).to_have_attribute("data-reached", str(sum(front[knee]["reached"])))
    expect(view).to_have_attribute("data-poses", str(len(front[knee]["poses"])))
    page.locator("#front-plot circle.front-point").last.click()
    last = front[-1]
    expect(view).to_have_attribute("data-reached", str(sum(last["reached"])))
    expect(view).to_have_attribute("data-targets", str(len(result["view"]["targets"])))
    expect(rows.last).to_have_class(re.compile("selected"))
    expect(page.locator("#lengths-table tbody tr")).to_have_count(len(last["lengths"]))
    expect(page.locator("#best-objective")).to_have_text(
        shown(last["objectives"]["total_length"], "cm")
    )
    OUTPUT.mkdir(exist_ok=True)
    page.locator("#front-view").screenshot(path=str(OUTPUT / "front-view.png"))


def test_two_succeeded_runs_compare_side_by_side(page: Page, service: Service) -> None:
    """Two runs of seeds 1 and 2, ticked in the job list: the compare view tables them as
    GET /v1/compare does (the seed differs, each objective as its result has it) and draws
    one convergence curve per job with a point per generation; a running or failed job
    cannot be ticked."""
    signed_in(page)
    ids = []
    for seed in (1, 2):
        fill_job(page, population=6, generations=2, mode="fast")
        page.fill("#seed", str(seed))
        page.click("#submit-job")
        if ids:  # the view moves on to the new job
            expect(page.locator("#job-id")).not_to_have_text(ids[0])
        jid = opened_job_id(page)
        expect(page.locator("#job-state")).to_have_text("succeeded")
        ids.append(jid)
    button = page.locator("#compare-btn")
    for jid in ids:
        box = page.locator(f'#jobs-table tbody tr[data-job-id="{jid}"] .compare-pick')
        expect(box).to_be_enabled()
        expect(button).to_be_disabled()  # one ticked is not enough
        box.check()
    expect(button).to_have_text("Compare 2")
    button.click()
    view = page.locator("#compare-view")
    expect(view).to_be_visible()
    expect(page.locator("#compare-note")).to_have_text("2 jobs · settings that differ: seed")
    results = [result_of(service, jid) for jid in ids]
    seed_row = page.locator('#compare-table tbody tr[data-row="seed"] td')
    expect(seed_row).to_have_text(["1", "2"])
    objective = page.locator('#compare-table tbody tr[data-row^="objective"] td')
    expect(objective).to_have_text([f"{r['best']['objective']:.6g}" for r in results])
    expect(page.locator("#compare-table thead th")).to_have_text(["", *(j[:8] for j in ids)])
    expect(page.locator("#compare-plot")).to_have_attribute("data-lines", "2")
    for jid in ids:
        expect(page.locator(f'#compare-plot path[data-job="{jid}"]')).to_have_attribute(
            "data-points", "2"
        )


def test_the_joint_inputs_show_their_whole_values(page: Page) -> None:
    """Every joint input of the pre-filled built-in robot holds its value without cutting it
    off (r_min 10.22 lost its last digit to the number spinner, a spine's [2.173, 26.076]
    its bracket)."""
    signed_in(page)
    cut = """() => [...document.querySelectorAll('#joints-table input')]
        .filter((i) => i.scrollWidth > i.clientWidth).map((i) => [i.id, i.value])"""
    values = page.evaluate(
        "() => [...document.querySelectorAll('#joints-table input')].map(i => i.value)"
    )
    assert "10.22" in values and "[2.173, 26.076]" in values
    assert page.evaluate(cut) == []


def test_surface_targets_and_the_approach_from_normals_on_the_form(page: Page, tmp_path):
    """A 5 mm plate (STEP in mm) has no voxel at pitch 3: with a surface spacing it uploads
    as surface targets, a normal cone keeps its underside in the preview, and the job sends
    the surface block and the approach from the normals."""
    import trimesh
    from cad_files import step_text

    path = tmp_path / "plate.step"
    path.write_text(step_text(trimesh.creation.box(extents=(100.0, 60.0, 5.0)), "mm"))
    signed_in(page)
    info = page.locator("#ws-info")
    page.fill("#ws-pitch", "3")
    page.fill("#ws-translation-2", "40")
    page.fill("#ws-surface-spacing", "1")
    page.set_input_files("#stl-file", str(path))
    expect(info).to_contain_text("on the surface")
    whole = int(info.get_attribute("data-targets") or 0)
    assert 40 <= whole <= 80  # 136 cm^2 at spacing 1 cm
    for k, v in enumerate(("0", "0", "-1")):
        page.fill(f"#ws-surface-normal-{k}", v)
    page.fill("#ws-surface-angle", "30")
    expect(info).not_to_have_attribute("data-targets", str(whole))
    under = int(info.get_attribute("data-targets") or 0)
    assert 0 < under < whole
    bounds = info.get_attribute("data-bounds") or ""
    assert re.search(r"39\.75\d*\],\[", bounds), bounds  # the underside, z = 39.75
    view = page.locator("#ws-view")
    expect(view).to_have_attribute("data-arrows", "0")
    page.fill("#max_angle", "30")
    page.check("#approach-normals")
    expect(view).to_have_attribute("data-arrows", str(under))  # one per underside target
    page.fill("#population", "4")
    page.fill("#generations", "1")
    posted: list[dict] = []
    page.on("request", lambda r: posted.append(r.post_data_json)
            if r.method == "POST" and r.url.endswith("/v1/jobs") else None)  # fmt: skip
    page.click("#submit-job")
    opened_job_id(page)
    ws = posted[0]["problem"]["workspace"]
    assert ws["surface"] == {"spacing": 1, "faces": {"normal": [0, 0, -1], "max_angle": 30}}
    assert ws["approach"] == {"max_angle": 30, "from_normals": True}
    expect(page.locator("#job-state")).to_have_text("succeeded", timeout=600_000)
    expect(page.locator("#view3d")).to_have_attribute("data-targets", str(under))
