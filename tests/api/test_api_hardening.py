"""Hostile input at the API's edge: bodies capped before parsing, the token checked before
the body, 422s that echo only an excerpt, ids checked before the store, security headers,
the docs from this package, and builds stopped at their time and memory limits."""

import json
import re
import time

import pytest
import trimesh
from api_helpers import ALICE, JOB

from worker.settings import Settings

HEADERS = {
    "x-content-type-options": "nosniff",
    "x-frame-options": "DENY",
    "referrer-policy": "no-referrer",
}


def slabs(n: int, x: float, y: float) -> bytes:
    """n stacked boxes x by y by 0.5 cm, 4 cm apart: a small file, a costly grid."""
    parts = [
        trimesh.creation.box(extents=(x, y, 0.5)).apply_translation((0, 0, 4.0 * i))
        for i in range(n)
    ]
    return trimesh.util.concatenate(parts).export(file_type="stl")


def test_a_job_body_over_the_cap_is_refused_as_it_arrives(make_client, store):
    client = make_client(max_body_bytes=1000)
    big = {**JOB, "problem": {"workspace": {"points": [[1.0, 2.0, 3.0]] * 100}}}
    r = client.post("/v1/jobs", json=big, headers=ALICE)
    limit = {"detail": "request body exceeds the limit of 1000 bytes"}
    assert (r.status_code, r.json()) == (413, limit)
    assert r.headers["x-content-type-options"] == "nosniff"
    assert client.post("/v1/jobs", json=JOB, headers=ALICE).status_code == 202


def post_endless_body(settings, path, chunk, headers=()):
    """POST path straight through ASGI to an app with these settings, the body chunk after
    chunk without end (and no Content-Length): (the messages the app sent, the chunks it
    read)."""
    import anyio

    from api.main import create_app

    app = create_app(settings)
    received, sent = 0, []

    async def receive():
        nonlocal received
        received += 1
        return {"type": "http.request", "body": chunk, "more_body": True}

    async def send(message):
        sent.append(message)

    scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
        "scheme": "http", "path": path, "raw_path": path.encode(), "query_string": b"",
        "root_path": "", "client": ("127.0.0.1", 1), "server": None,
        "headers": [*headers, (b"content-type", b"application/json")],
    }  # fmt: skip
    anyio.run(app, scope, receive, send)
    return sent, received


def test_a_body_without_content_length_is_cut_off_at_the_cap(store):
    """Straight through ASGI: chunks with no Content-Length stop being read at the cap."""
    sent, received = post_endless_body(
        Settings(max_body_bytes=10_000),
        "/v1/jobs",
        b"[" * 4096,
        [(b"authorization", ALICE["Authorization"].encode())],
    )
    assert sent[0]["status"] == 413
    assert json.loads(sent[1]["body"]) == {
        "detail": "request body exceeds the limit of 10000 bytes"
    }
    assert received == 3  # 12 KiB read, then no more


@pytest.mark.parametrize(
    "body",
    [b"{" * 100_000, json.dumps({"problem": {"workspace": {"points": [[0, 0, 0]] * 200_000}}})],
    ids=["unparseable", "huge"],
)
def test_the_token_is_checked_before_the_body_is_read(client, body):
    for headers in [{}, {"Authorization": "Bearer wrong-token-12345"}]:
        headers = {**headers, "Content-Type": "application/json"}
        r = client.post("/v1/jobs", content=body, headers=headers)
        assert (r.status_code, r.json()) == (401, {"detail": "missing or invalid API token"})
        assert r.headers["www-authenticate"] == "Bearer"


def test_a_422_echoes_only_an_excerpt_of_the_input(client):
    name = "x" * 100_000
    r = client.post("/v1/jobs", json={"problem": {"workspace": {"builtin": name}}}, headers=ALICE)
    assert r.status_code == 422
    (error,) = r.json()["detail"]
    assert error["input"] == "x" * 100 + "…"
    assert error["msg"].startswith("Value error, unknown built-in workspace 'xxx")
    assert len(error["msg"]) == 501 and error["msg"].endswith("…")
    points = [[float(i), 0.0, 0.0] for i in range(100_001)]  # one over the cap
    r = client.post("/v1/jobs", json={"problem": {"workspace": {"points": points}}}, headers=ALICE)
    assert r.status_code == 422 and len(r.content) < 2000
    (error,) = r.json()["detail"]
    assert error["loc"] == ["body", "problem", "workspace", "points"]
    assert error["input"].startswith("[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], ")
    assert error["input"].endswith("…") and len(error["input"]) == 101
    # short inputs are shown as they are
    r = client.post("/v1/jobs", json={**JOB, "population": "8"}, headers=ALICE)
    (error,) = r.json()["detail"]
    assert (error["loc"], error["input"], error["type"]) == (
        ["body", "population"],
        "8",
        "int_type",
    )


@pytest.mark.parametrize("suffix", ["", "/result", "/cancel", "/events"])
@pytest.mark.parametrize("jid", ["0" * 32 + ":events", "0" * 32 + ":res:0", "*", "0" * 32 + "\n"])
def test_what_is_no_job_id_is_not_found_before_the_store(client, store, jid, suffix):
    # the keys such an id would name exist, of another type than a job's hash
    store.r.xadd(f"crd:job:{'0' * 32}:events", {"x": "1"})
    store.r.rpush(f"crd:job:{'0' * 32}:res:0", "x")
    method = "POST" if suffix == "/cancel" else "GET"
    from urllib.parse import quote

    r = client.request(method, f"/v1/jobs/{quote(jid, safe='')}{suffix}", headers=ALICE)
    assert (r.status_code, r.json()) == (404, {"detail": "job not found"})


def test_what_is_no_workspace_id_is_not_found(client, store):
    store.r.sadd(f"crd:ws:{'0' * 32}:jobs", "x")
    r = client.get(f"/v1/workspaces/{'0' * 32}:jobs", headers=ALICE)
    assert (r.status_code, r.json()) == (404, {"detail": "workspace not found"})


@pytest.mark.parametrize(
    "method, path, status",
    [("GET", "/", 200), ("GET", "/healthz", 200), ("GET", "/static/style.css", 200),
     ("GET", "/v1/jobs", 401), ("GET", "/nope", 404), ("GET", "/openapi.json", 200),
     ("POST", "/v1/jobs", 422)],
)  # fmt: skip
def test_security_headers_on_every_response(client, method, path, status):
    r = client.request(method, path, headers=ALICE if status == 422 else {}, content=b"{}")
    assert r.status_code == status
    for k, v in HEADERS.items():
        assert r.headers[k] == v
    csp = r.headers["content-security-policy"]
    assert "default-src 'none'" in csp and "script-src 'self';" in csp
    assert "frame-ancestors 'none'" in csp and "unsafe" not in csp


@pytest.mark.parametrize("page, assets", [
    ("/docs", ["/static/docs/swagger-ui-bundle.js", "/static/docs/swagger-ui.css"]),
    ("/redoc", ["/static/docs/redoc.standalone.js"]),
])  # fmt: skip
def test_the_docs_load_their_assets_from_this_service(client, page, assets):
    r = client.get(page)
    assert r.status_code == 200
    urls = re.findall(r'(?:src|href)="([^"]+)"', r.text)
    assert set(assets) <= set(urls)
    assert not [u for u in urls if "//" in u]  # nothing from another host
    assert "fonts.googleapis" not in r.text
    for url in assets:
        a = client.get(url)
        assert a.status_code == 200 and len(a.content) > 100_000
    assert "'unsafe-inline'" in r.headers["content-security-policy"]  # the inline start-up


def test_an_upload_whose_voxelising_runs_too_long_is_stopped(make_client, store):
    # the slabs cost hundreds of times the box below to voxelise; the limit is a share of
    # the slabs' own build time measured in this run, so that it stops the one and lets the
    # other through on a fast machine as on a loaded one
    data = slabs(25, 4400, 30)  # 15 KB; a costly grid, just under the grid cap
    free = make_client(build_workers=1)
    t0 = time.perf_counter()
    r = free.post("/v1/workspaces", files={"file": ("slabs.stl", data)}, data={"pitch": "1"},
                  headers=ALICE)  # fmt: skip
    took = time.perf_counter() - t0
    assert r.status_code == 422 and "no voxel centre" in r.json()["detail"]  # built in full
    limit = float(f"{took / 6:.3g}")
    client = make_client(build_time_limit=limit, build_workers=1)
    r = client.post("/v1/workspaces", files={"file": ("slabs.stl", data)}, data={"pitch": "1"},
                    headers=ALICE)  # fmt: skip
    assert (r.status_code, r.json()) == (422, {"detail": (
        f"building the workspace took longer than the limit of {limit:g} s: use a coarser "
        "pitch, or a smaller or simpler part")})  # fmt: skip
    box = trimesh.creation.box(extents=(30, 30, 30)).export(file_type="stl")
    r = client.post("/v1/workspaces", files={"file": ("box.stl", box)}, data={"pitch": "10"},
                    headers=ALICE)  # fmt: skip
    assert r.status_code == 201 and r.json()["n_targets"] == 27  # the builder still works
    assert list(store.r.scan_iter("crd:ws:*")) == [f"crd:ws:{r.json()['id']}".encode()]


def test_an_upload_that_needs_too_much_memory_is_refused(make_client, store):
    client = make_client(build_memory_mb=1024, build_workers=1)
    box = trimesh.creation.box(extents=(400, 400, 100)).export(file_type="stl")  # 684 bytes
    r = client.post("/v1/workspaces", files={"file": ("big.stl", box)}, data={"pitch": "1"},
                    headers=ALICE)  # 16e6 cells: more than a GiB to voxelise  # fmt: skip
    assert (r.status_code, r.json()) == (422, {"detail": (
        "building the workspace needed more than the limit of 1024 MiB of memory: use a "
        "coarser pitch, or a smaller or simpler part")})  # fmt: skip
    assert list(store.r.scan_iter("crd:ws:*")) == []


def test_a_job_whose_targets_take_too_long_to_build_is_refused(make_client, store):
    # a limit far below the time that loading and voxelising the part takes (tens of ms
    # even with warm caches), so the limit, not the target cap checked after voxelising,
    # refuses it on a fast machine as on a loaded one
    client = make_client(build_time_limit=0.001, build_workers=1)
    body = {**JOB, "problem": {"workspace": {"builtin": "mobile_platform", "pitch": 0.4}}}
    r = client.post("/v1/jobs", json=body, headers=ALICE)  # 737,040 voxels
    assert (r.status_code, r.json()) == (422, {"detail": (
        "building the workspace took longer than the limit of 0.001 s: use a coarser pitch, "
        "or a smaller or simpler part")})  # fmt: skip
    assert client.get("/v1/jobs", headers=ALICE).json()["count"] == 0


def test_the_build_pool_refuses_when_busy_and_recovers_from_a_kill():
    """A build stuck in compiled code (sum over a huge range never returns to Python) is
    killed after its limit and grace; builds waiting meanwhile wait on the event loop, the
    owner's beyond its share are refused at once (429), and so is everyone's when the
    queue is full (503); the next build runs in the replaced process."""
    import asyncio

    from api.builds import GRACE, BuildBusy, BuildPool, BuildQuota, BuildRefused

    pool = BuildPool(1, 0.5, 2048, queue=1, per_owner=2)

    async def scenario() -> None:
        assert await pool.run("a", abs, -3) == 3  # started
        stuck = asyncio.create_task(pool.run("a", sum, range(10**13)))
        await asyncio.sleep(0.1)  # it holds the one process
        waiting = asyncio.create_task(pool.run("a", abs, -1))  # a's second: it waits
        await asyncio.sleep(0.05)
        t0 = time.monotonic()
        with pytest.raises(BuildQuota, match="2 workspace builds running or waiting"):
            await pool.run("a", abs, -1)
        with pytest.raises(BuildBusy, match="1 workspace builds are waiting") as busy:
            await pool.run("b", abs, -1)
        assert not isinstance(busy.value, BuildQuota) and busy.value.retry_after >= 1
        assert time.monotonic() - t0 < 0.1  # refused at once
        with pytest.raises(BuildRefused, match=r"longer than the limit of 0\.5 s"):
            await asyncio.wait_for(stuck, 0.5 + GRACE + 30)
        assert await asyncio.wait_for(waiting, 30) == 1  # in the replaced process
        assert await pool.run("b", abs, -2) == 2

    try:
        asyncio.run(scenario())
    finally:
        pool.close()


def test_one_owner_leaves_a_builder_to_the_others():
    """Two processes, one build of an owner at a time: b's build runs at once while a's
    second waits for a's first."""
    import asyncio

    from api.builds import BuildPool

    pool = BuildPool(2, 5.0, 2048)

    async def scenario() -> list[str]:
        done: list[str] = []

        async def build(owner: str, seconds: float) -> None:
            await pool.run(owner, time.sleep, seconds)
            done.append(owner)

        await pool.run("a", abs, -1)  # both started
        await pool.run("b", abs, -1)
        tasks = [asyncio.create_task(build("a", 1.0)), asyncio.create_task(build("a", 0.1))]
        await asyncio.sleep(0.05)
        tasks.append(asyncio.create_task(build("b", 0.1)))
        await asyncio.gather(*tasks)
        return done

    try:
        assert asyncio.run(scenario()) == ["b", "a", "a"]
    finally:
        pool.close()


@pytest.mark.parametrize("path", ["/healthz", "/v1/builtinsZZ", "/v1/builtins", "/nope"])
def test_a_body_without_a_token_is_refused_unread_on_every_path(store, path):
    """Straight through ASGI: no path (a public one, one that only starts like it, one that
    does not exist) reads a byte of a body before its token is checked."""
    sent, received = post_endless_body(Settings(), path, b"x" * 4096)
    assert (sent[0]["status"], received) == (401, 0)
    assert json.loads(sent[1]["body"]) == {"detail": "missing or invalid API token"}
    assert (b"x-content-type-options", b"nosniff") in sent[0]["headers"]


@pytest.mark.parametrize(
    "body",
    [b'{"problem":{"name":"\\ud800"}}',
     json.dumps({**JOB, "problem": {**JOB["problem"], "name": "\ud800"}}).encode()],
    ids=["alone", "in-a-job"],
)  # fmt: skip
def test_a_lone_surrogate_is_a_422_with_the_security_headers(client, body):
    r = client.post("/v1/jobs", content=body, headers={**ALICE, "Content-Type": "application/json"})
    assert r.status_code == 422
    assert r.headers["content-type"] == "application/json"
    assert "\\ud800" in r.text or "\\\\ud800" in r.text
    assert all(r.headers[k] == v for k, v in HEADERS.items())
