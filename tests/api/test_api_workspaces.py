"""STL uploads: voxelised and stored per owner; size-capped while they arrive."""

import json

import anyio
import pytest
import trimesh
from api_helpers import ALICE, BOB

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
        "volume": pytest.approx(27000.0),
    }  # fmt: skip
    assert client.get(f"/v1/workspaces/{ws['id']}", headers=ALICE).json() == ws
    assert upload(client, BOX, pitch="5").json()["n_targets"] == 216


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
