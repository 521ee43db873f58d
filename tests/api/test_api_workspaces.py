"""Uploads of CAD and point files: placed, voxelised and stored per owner; previewed placed
anew; size-capped while they arrive."""

import json

import anyio
import numpy as np
import pytest
import trimesh
from api_helpers import ALICE, BOB, ROBOT
from cad_files import CORRUPT_MESSAGES, corrupt, obj_text

from core.problem.builtins import DATA

BOX = trimesh.creation.box(extents=(30, 30, 30)).export(file_type="stl")  # 684 bytes


def upload(client, data, headers=ALICE, **form):
    return client.post(
        "/v1/workspaces", files={"file": ("box.stl", data)}, data=form, headers=headers
    )


def test_a_box_becomes_1000_targets_at_pitch_3(client):
    r = upload(client, BOX)
    assert r.status_code == 201
    ws = r.json()
    assert ws == {
        "id": ws["id"], "kind": "mesh", "source": "box.stl", "n_targets": 1000, "pitch": 3.0,
        "bounds": [[-13.5, -13.5, -13.5], [13.5, 13.5, 13.5]], "bodies": 1,
        "volume": pytest.approx(27000.0), "format": "stl", "units": "cm", "stated_units": None,
        "placement": IDENTITY, "extent": [30.0, 30.0, 30.0], "centroid": [0.0, 0.0, 0.0],
        "warnings": [], "quota": {"uploads": 1, "max_uploads": 50, "bytes": ws["quota"]["bytes"],
                                  "max_bytes": 128 * 2**20},
    }  # fmt: skip
    assert client.get(f"/v1/workspaces/{ws['id']}", headers=ALICE).json() == ws
    assert upload(client, BOX, pitch="5").json()["n_targets"] == 216


IDENTITY = {"units": None, "scale": 1.0, "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "translation": [0, 0, 0]}  # fmt: skip
BOX_MM = obj_text(trimesh.creation.box(extents=(300, 300, 300)).vertices,
                  trimesh.creation.box(extents=(300, 300, 300)).faces)  # fmt: skip
POSE = {"units": "mm", "rotation": "0, 0, 90", "translation": "[50, 0, 20]"}
POSED_BOUNDS = [[36.5, -13.5, 6.5], [63.5, 13.5, 33.5]]  # the cm box, moved by (50, 0, 20)


def test_an_mm_obj_with_a_pose_gives_the_cm_boxs_targets_moved(client):
    r = client.post("/v1/workspaces", files={"file": ("part.obj", BOX_MM)}, data=POSE,
                    headers=ALICE)  # fmt: skip
    assert r.status_code == 201, r.text
    ws = r.json()
    assert (ws["format"], ws["units"], ws["n_targets"]) == ("obj", "mm", 1000)
    assert ws["bounds"] == POSED_BOUNDS and ws["centroid"] == pytest.approx([50, 0, 20])
    assert ws["placement"] == {"units": "mm", "scale": 1.0, "translation": [50, 0, 20],
                               "rotation": [[0, -1, 0], [1, 0, 0], [0, 0, 1]]}  # fmt: skip
    assert ws["extent"] == pytest.approx([30, 30, 30]) and ws["warnings"] == []


@pytest.mark.parametrize("fmt", list(CORRUPT_MESSAGES))
def test_a_corrupt_file_of_each_format_is_a_422_naming_the_problem(client, fmt):
    mesh = trimesh.load(DATA / "mobile_platform.stl", process=True)
    r = client.post("/v1/workspaces", files={"file": (f"part.{fmt}", corrupt(fmt, mesh))},
                    headers=ALICE)  # fmt: skip
    assert r.status_code == 422
    assert CORRUPT_MESSAGES[fmt] in r.json()["detail"]


@pytest.mark.parametrize(
    ("form", "loc", "message"),
    [
        ({"units": "km"}, ["body", "units"], "Input should be 'mm', 'cm', 'm' or 'in'"),
        ({"translation": "1, 2"}, ["body", "translation"], "Field required"),
        ({"translation": "[1, 2"}, ["body", "translation"], "translation must be a JSON list"),
        ({"rotation": "[[1,0,0],[0,1,0],[0,0,-1]]"}, ["body", "rotation"], "determinant +1"),
        ({"scale": "0"}, ["body", "scale"], "Input should be greater than or equal to 0.000001"),
    ],
)
def test_a_bad_placement_is_a_422_naming_the_field(client, form, loc, message):
    r = upload(client, BOX, **form)
    assert r.status_code == 422
    (err,) = r.json()["detail"]
    assert err["loc"][:2] == loc and message in err["msg"], err


def test_a_part_far_over_10_m_is_hinted_at(client):
    big = trimesh.creation.box(extents=(1500, 1500, 1500)).export(file_type="stl")
    ws = upload(client, big, pitch="100").json()
    assert ws["warnings"] == [
        "the part spans 1500 x 1500 x 1500 cm, over 10 m read in cm: if its numbers are in "
        "other units, set units: mm (it then spans 150 x 150 x 150 cm)"
    ]


def test_a_preview_places_the_upload_anew_with_the_robots_reach(client):
    wid = upload(client, BOX).json()["id"]
    r = client.post(f"/v1/workspaces/{wid}/preview", json={}, headers=ALICE)
    same = r.json()  # nothing given: as uploaded
    assert (r.status_code, same["n_targets"], same["bounds"]) == (200, 1000, BOX_BOUNDS)
    assert same["base"] is None and len(same["points"]) == 1000
    body = {"translation": [0, 0, 50], "robot": ROBOT, "points": 10}
    r = client.post(f"/v1/workspaces/{wid}/preview", json=body, headers=ALICE)
    moved = r.json()
    assert r.status_code == 200, r.text
    assert moved["bounds"] == [[-13.5, -13.5, 36.5], [13.5, 13.5, 63.5]]
    assert moved["centroid"] == pytest.approx([0, 0, 50]) and moved["pitch"] == 3.0
    # 10 targets spread from the first to the last, all of them on the grid
    pts = np.array(moved["points"])
    assert pts.shape == (10, 3) and pts[0].tolist() == [-13.5, -13.5, 36.5]
    assert pts[-1].tolist() == [13.5, 13.5, 63.5]
    assert np.all((pts - pts[0]) % 3 == 0)
    assert moved["base"] == {
        "position": [0, 0, 0], "tangent": [0, 0, 1], "longest_reach": 125.0,
        "nearest_target": pytest.approx(np.sqrt(36.5**2 + 2 * 1.5**2)), "beyond_reach": 0,
    }  # fmt: skip
    assert moved["warnings"] == []
    # far away: the preview and a job with the same block say why no design reaches it
    body = {"translation": [0, 0, 1000], "robot": ROBOT, "points": 0}
    far = client.post(f"/v1/workspaces/{wid}/preview", json=body, headers=ALICE).json()
    reason = (
        "no target can be reached: the nearest target is 986.5 cm from the robot's base at "
        "(0, 0, 0), farther than the longest reach of any design, 125 cm (every length at "
        "its upper bound); check the workspace's units and translation, the base position "
        "or the length bounds"
    )
    assert far["warnings"] == [reason] and far["points"] == []
    job = {"problem": {"workspace": {"id": wid, "translation": [0, 0, 1000]}, "robot": ROBOT}}
    r = client.post("/v1/jobs", json=job, headers=ALICE)
    assert (r.status_code, r.json()) == (422, {"detail": reason})


BOX_BOUNDS = [[-13.5, -13.5, -13.5], [13.5, 13.5, 13.5]]


def test_a_job_places_the_upload_as_its_block_says(client, store):
    from worker.jobs import stored_workspace

    wid = client.post("/v1/workspaces", files={"file": ("part.obj", BOX_MM)}, data=POSE,
                      headers=ALICE).json()["id"]  # fmt: skip
    robot = {**ROBOT, "base_position": [50, 0, -40]}
    # the id alone: the upload's placement and pitch, written out in the stored spec
    r = client.post("/v1/jobs", json={"problem": {"workspace": {"id": wid}, "robot": robot}},
                    headers=ALICE)  # fmt: skip
    assert r.status_code == 202, r.text
    assert (r.json()["n_targets"], r.json()["warnings"]) == (1000, [])
    spec = store.job(r.json()["id"])["spec"]["problem"]["workspace"]
    assert spec == {
        "id": wid, "pitch": 3.0, "units": "mm", "scale": 1.0, "translation": [50, 0, 20],
        "rotation": [[0, -1, 0], [1, 0, 0], [0, 0, 1]], "builtin": None, "file": None,
        "stl": None, "points": None, "surface": None, "approach": None,
    }  # fmt: skip
    # a new pose and pitch: the file placed anew, the same targets as its preview
    block = {"units": "mm", "translation": [0, 10, 0], "pitch": 5}
    preview = client.post(f"/v1/workspaces/{wid}/preview", json=block, headers=ALICE).json()
    r = client.post("/v1/jobs", json={"problem": {"workspace": {"id": wid, **block},
                                                  "robot": ROBOT}}, headers=ALICE)  # fmt: skip
    assert r.status_code == 202, r.text
    assert r.json()["n_targets"] == preview["n_targets"] == 216
    spec = store.job(r.json()["id"])["spec"]["problem"]["workspace"]
    # the rotation left out is the upload's
    assert spec["rotation"] == [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    assert (spec["translation"], spec["pitch"]) == ([0, 10, 0], 5)
    from core.spec import WorkspaceSpec

    placed = WorkspaceSpec.model_validate(spec)
    # as a worker builds it (a mesh gives no directions)
    ws, directions = stored_workspace(store, wid, placed.pitch, placed.placement())
    assert directions is None
    assert ws.bounds.tolist() == preview["bounds"] == [[-12.5, -2.5, -12.5], [12.5, 22.5, 12.5]]
    np.testing.assert_array_equal(ws.points, np.array(preview["points"]))


def test_previews_of_others_or_bad_blocks_are_refused(client):
    wid = upload(client, BOX).json()["id"]
    r = client.post(f"/v1/workspaces/{wid}/preview", json={}, headers=BOB)
    assert (r.status_code, r.json()) == (404, {"detail": "workspace not found"})
    r = client.post(f"/v1/workspaces/{wid}/preview", json={"rotation": [0, 90]}, headers=ALICE)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "rotation"]
    r = client.post(f"/v1/workspaces/{wid}/preview", json={"units": "m"}, headers=ALICE)
    assert r.status_code == 422
    assert r.json()["detail"].startswith("grid too large: the grid at pitch 3 cm has 1000 x")


def test_others_workspaces_are_not_found(client):
    wid = upload(client, BOX).json()["id"]
    for path in (f"/v1/workspaces/{wid}", "/v1/workspaces/nope"):
        r = client.get(path, headers=BOB)
        assert (r.status_code, r.json()) == (404, {"detail": "workspace not found"})


def test_garbage_is_not_an_stl(client):
    r = upload(client, b"\x00garbage" * 20)
    assert r.status_code == 422
    assert r.json()["detail"].startswith("not an STL file: expected a binary STL")


def test_an_open_mesh_is_refused(client):
    mesh = trimesh.creation.box(extents=(30, 30, 30))
    mesh.update_faces([True] * 11 + [False])
    r = upload(client, mesh.export(file_type="stl"))
    assert r.status_code == 422
    assert r.json()["detail"].startswith("mesh is not watertight")


def test_too_many_voxels(make_client):
    r = upload(make_client(max_targets=999), BOX)
    assert r.status_code == 422
    assert r.json()["detail"].startswith("too many voxels: 1000 targets at pitch 3 cm")


def test_a_bad_pitch_is_a_validation_error(client):
    r = upload(client, BOX, pitch="0")
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "pitch"]


LIMIT = {"detail": "upload exceeds the limit of 1000 bytes"}


def test_uploads_over_the_limit_are_refused(make_client, store):
    client = make_client(max_upload_bytes=1000)
    assert upload(client, BOX).status_code == 201  # 684 bytes
    r = upload(client, BOX + b" " * 317)  # one byte over, the form itself well within
    assert (r.status_code, r.json()) == (413, LIMIT)
    r = upload(client, b"x" * 10**6)  # refused on its Content-Length
    assert (r.status_code, r.json()) == (413, LIMIT)
    assert len(list(store.r.scan_iter("crd:ws:*"))) == 1


def test_a_chunked_upload_is_cut_off_while_it_arrives(store):
    """Straight through ASGI (the TestClient reads the whole body first): the app must stop
    receiving soon after the limit, not read 64 MB."""
    from api.main import create_app
    from worker.settings import Settings

    app = create_app(Settings(max_upload_bytes=1000))
    head = (
        b'--B\r\nContent-Disposition: form-data; name="file"; filename="big.stl"\r\n'
        b"Content-Type: application/octet-stream\r\n\r\n"
    )
    chunks = [head] + [b"x" * 65536] * 1000
    received, sent = 0, []

    async def receive():
        nonlocal received
        received += 1
        return {"type": "http.request", "body": chunks[received - 1], "more_body": True}

    async def send(message):
        sent.append(message)

    scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
        "scheme": "http", "path": "/v1/workspaces", "raw_path": b"/v1/workspaces",
        "query_string": b"", "root_path": "", "client": ("127.0.0.1", 1), "server": None,
        "headers": [(b"authorization", ALICE["Authorization"].encode()),
                    (b"content-type", b"multipart/form-data; boundary=B")],
    }  # fmt: skip
    anyio.run(app, scope, receive, send)
    assert sent[0]["status"] == 413
    assert json.loads(sent[1]["body"]) == LIMIT
    assert received == 3  # 64 KiB of headroom for the form's framing, then no more


def test_a_job_takes_an_uploaded_file_as_an_obstacle_placed_by_its_block(client):
    wid = client.post("/v1/workspaces", files={"file": ("crate.obj", BOX_MM)}, data={"units": "mm"},
                      headers=ALICE).json()["id"]  # fmt: skip
    problem = {"workspace": {"points": [[0, 0, 60]]}, "robot": ROBOT}

    def submit(obstacle, headers=ALICE):
        body = {"problem": {**problem, "obstacles": [obstacle]}}
        return client.post("/v1/jobs", json=body, headers=headers)

    # the file in mm, 30 cm across about its own origin: around the base unless moved
    r = submit({"id": wid, "units": "mm"})
    assert r.status_code == 422
    assert r.json()["detail"].startswith("obstacles: the robot's base (0, 0, 0) lies inside")
    r = submit({"id": wid, "units": "mm", "translation": [40, 0, 0]})
    assert r.status_code == 202, r.text
    r = submit({"id": wid, "units": "mm", "translation": [40, 0, 0]}, headers=BOB)
    assert (r.status_code, r.json()) == (
        422, {"detail": f"obstacles.0: uploaded file id {wid!r} not found"}
    )  # fmt: skip
    r = submit({"file": "/etc/crate.stl"})
    assert r.status_code == 422
    assert r.json()["detail"].startswith("obstacles.0: file: file paths are not accepted here")


WELDS = b"x,y,z,nx,ny,nz\n0,300,0,0,2,0\n50,300,0,0,3,4\n"  # mm; directions not unit


def test_an_uploaded_point_files_directions_reach_the_workers_approach(client, store):
    from worker import engine

    r = client.post("/v1/workspaces", files={"file": ("welds.csv", WELDS)},
                    data={"units": "mm"}, headers=ALICE)  # fmt: skip
    assert r.status_code == 201, r.text
    wid = r.json()["id"]
    robot = {**ROBOT, "base_position": [0, 0, 0]}
    for block, points, directions in [
        # as uploaded: the targets with their directions, normalised
        ({}, [[0, 30, 0], [5, 30, 0]], [[0, 1, 0], [0, 0.6, 0.8]]),
        # placed anew: the directions turn with the points
        ({"rotation": [0, 0, 90]}, [[-30, 0, 0], [-30, 5, 0]], [[-1, 0, 0], [-0.6, 0, 0.8]]),
    ]:
        ws = {"id": wid, **block, "approach": {"max_angle": 15}}
        r = client.post("/v1/jobs", json={"problem": {"workspace": ws, "robot": robot}},
                        headers=ALICE)  # fmt: skip
        assert r.status_code == 202, r.text
        jid = r.json()["id"]
        engine._PROBLEMS.clear()  # a fresh worker process
        problem = engine.job_problem(store, jid, store.job(jid)["spec"])
        np.testing.assert_allclose(problem.workspace.points, points, atol=1e-12)
        ap = problem.constraints.approach
        np.testing.assert_allclose(ap.directions, directions, atol=1e-15)
        assert ap.max_angle == 15.0
    # a point file without directions, or a mesh, needs approach.direction, and says so
    plain = client.post("/v1/workspaces", files={"file": ("plain.csv", b"0,30,0\n")},
                        headers=ALICE).json()["id"]  # fmt: skip
    for wid in (plain, upload(client, BOX).json()["id"]):
        ws = {"id": wid, "approach": {"max_angle": 15}}
        r = client.post("/v1/jobs", json={"problem": {"workspace": ws, "robot": robot}},
                        headers=ALICE)  # fmt: skip
        assert (r.status_code, r.json()) == (422, {"detail": NO_DIRECTIONS})


NO_DIRECTIONS = (
    "workspace.approach: approach.direction is needed: this file's targets carry no "
    "directions (a CSV point file may give them as columns nx, ny, nz)"
)


def test_the_upload_quota_refuses_the_ninth_and_a_deletion_makes_room(make_client):
    """Finding 3: an owner's stored uploads are capped in bytes (here room for eight) and
    in number; the use is shown in the upload's metadata; another owner is unaffected."""
    one = upload(make_client(), BOX, pitch="3").json()
    size = one["quota"]["bytes"]
    assert one["quota"]["uploads"] == 1 and size > len(BOX)
    client = make_client(max_upload_bytes_per_owner=9 * size - 1, max_uploads_per_owner=20)
    ids = [one["id"]]
    for n in range(2, 9):
        r = upload(client, BOX, pitch="3")
        assert r.status_code == 201, r.text
        assert r.json()["quota"] == {"uploads": n, "max_uploads": 20, "bytes": n * size,
                                     "max_bytes": 9 * size - 1}  # fmt: skip
        ids.append(r.json()["id"])
    r = upload(client, BOX, pitch="3")
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 0
    assert r.json()["detail"].startswith(f"your 8 stored uploads take {8 * size} bytes")
    assert upload(client, BOX, headers=BOB, pitch="3").status_code == 201
    assert client.delete(f"/v1/workspaces/{ids[0]}", headers=ALICE).status_code == 204
    r = upload(client, BOX, pitch="3")
    assert r.status_code == 201 and r.json()["quota"]["uploads"] == 8
    got = client.get(f"/v1/workspaces/{ids[1]}", headers=ALICE).json()
    assert got["quota"] == {**r.json()["quota"]}
    counted = make_client(max_uploads_per_owner=8)
    assert upload(counted, BOX, pitch="3").status_code == 429  # the ninth by count


def test_deleting_an_upload(client, store):
    wid = upload(client, BOX, pitch="3").json()["id"]
    assert client.delete(f"/v1/workspaces/{wid}", headers=BOB).status_code == 404
    job = client.post("/v1/jobs", json={"problem": {"workspace": {"id": wid}, "robot": ROBOT}},
                      headers=ALICE)  # fmt: skip
    assert job.status_code == 202, job.text
    r = client.delete(f"/v1/workspaces/{wid}", headers=ALICE)
    assert r.status_code == 409
    assert r.json()["detail"].startswith("1 queued or running jobs use this upload")
    assert client.post(f"/v1/jobs/{job.json()['id']}/cancel", headers=ALICE).status_code == 202
    assert client.delete(f"/v1/workspaces/{wid}", headers=ALICE).status_code == 204
    assert client.get(f"/v1/workspaces/{wid}", headers=ALICE).status_code == 404
    assert client.delete(f"/v1/workspaces/{wid}", headers=ALICE).status_code == 404
    assert client.delete("/v1/workspaces/not-an-id", headers=ALICE).status_code == 404
    assert not store.r.exists(f"crd:ws:{wid}", f"crd:ws:{wid}:jobs")


def test_a_thin_step_part_uploads_previews_and_runs_as_surface_targets(client, store):
    """A 5 mm plate (STEP, mm) has no voxel at pitch 3; as surface targets it uploads, is
    previewed with a normal cone, and a job approaches its underside from the normals."""
    from cad_files import step_text

    from worker import engine

    plate = step_text(trimesh.creation.box(extents=(100.0, 60.0, 5.0)), "mm").encode()
    form = {"translation": "0,0,30"}
    r = client.post("/v1/workspaces", files={"file": ("plate.step", plate)}, data=form,
                    headers=ALICE)  # fmt: skip
    assert r.status_code == 422 and "no voxel centre lies inside the mesh" in r.text
    r = client.post("/v1/workspaces", files={"file": ("plate.step", plate)},
                    data={**form, "surface": '{"spacing": 1}'}, headers=ALICE)  # fmt: skip
    assert r.status_code == 201, r.text
    up = r.json()
    assert up["kind"] == "points" and 40 <= up["n_targets"] <= 80  # 136 cm^2 at 1 cm
    assert "normals" not in up
    lo, hi = np.array(up["bounds"])  # on the placed plate, its top and underside
    assert np.all(lo >= np.array([-5, -3, 29.75]) - 1e-6)
    assert np.all(hi <= np.array([5, 3, 30.25]) + 1e-6)
    assert (lo[2], hi[2]) == pytest.approx((29.75, 30.25), abs=1e-6)
    surface = {"spacing": 1, "faces": {"normal": [0, 0, -1], "max_angle": 30}}
    r = client.post(f"/v1/workspaces/{up['id']}/preview", json={"surface": surface},
                    headers=ALICE)  # fmt: skip
    assert r.status_code == 200, r.text
    under = r.json()
    np.testing.assert_allclose(np.array(under["points"])[:, 2], 29.75, atol=1e-6)
    assert under["normals"] == [[0, 0, -1]] * under["n_targets"]  # outward: down
    robot = {"joints": [{"base": 5, "spine": [19, 22], "top": 5, "r_min": 10}]}
    inward = {"from_normals": True, "max_angle": 30}
    block = {"id": up["id"], "surface": surface, "approach": inward}
    body = {"problem": {"workspace": block, "robot": robot}, "population": 4, "generations": 1}
    r = client.post("/v1/jobs", json=body, headers=ALICE)
    assert r.status_code == 202, r.text
    assert r.json()["n_targets"] == under["n_targets"]
    spec = store.job(r.json()["id"])["spec"]
    assert spec["problem"]["workspace"]["surface"]["faces"]["normal"] == [0, 0, -1]
    problem = engine.job_problem(store, r.json()["id"], spec)  # as a worker builds it
    np.testing.assert_array_equal(problem.workspace.points, np.array(under["points"]))
    ap = problem.constraints.approach
    np.testing.assert_allclose(ap.directions, np.tile([0, 0, 1.0], (ap.n_targets, 1)))
    # from_normals without surface targets is refused with the reason
    block = {"id": up["id"], "approach": inward}
    r = client.post("/v1/jobs", json={"problem": {"workspace": block, "robot": robot}},
                    headers=ALICE)  # fmt: skip
    assert r.status_code == 422 and "approach.from_normals" in r.text


def test_a_preview_gives_a_point_files_directions_and_a_meshs_triangles(client):
    """What a view draws: a CSV's per-point approach directions (turned by the rotation as
    the points are) and, asked with mesh, the placed mesh's triangles (an obstacle's)."""
    csv = b"x,y,z,nx,ny,nz\n0,0,0,0,0,2\n10,0,0,1,0,0\n0,10,0,0,-1,0\n"
    r = client.post("/v1/workspaces", files={"file": ("pts.csv", csv)}, headers=ALICE)
    assert r.status_code == 201, r.text
    assert "directions" not in r.json()
    r = client.post(f"/v1/workspaces/{r.json()['id']}/preview",
                    json={"rotation": [0, 0, 90], "points": 10}, headers=ALICE)  # fmt: skip
    assert r.status_code == 200, r.text
    view = r.json()
    np.testing.assert_allclose(view["points"], [[0, 0, 0], [0, 10, 0], [-10, 0, 0]], atol=1e-9)
    np.testing.assert_allclose(view["directions"], [[0, 0, 1], [0, 1, 0], [1, 0, 0]], atol=1e-9)
    assert view["mesh"] is None and view["normals"] is None
    wid = upload(client, BOX).json()["id"]
    r = client.post(f"/v1/workspaces/{wid}/preview",
                    json={"translation": [100, 0, 0], "mesh": True, "points": 0},
                    headers=ALICE)  # fmt: skip
    mesh = r.json()["mesh"]
    assert len(mesh["faces"]) == 12 and len(mesh["vertices"]) == 8  # the box's, merged
    np.testing.assert_allclose(np.min(mesh["vertices"], axis=0), [85, -15, -15])
    np.testing.assert_allclose(np.max(mesh["vertices"], axis=0), [115, 15, 15])
    r = client.post(f"/v1/workspaces/{wid}/preview", json={}, headers=ALICE)
    assert r.json()["mesh"] is None and r.json()["directions"] is None
