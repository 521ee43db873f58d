"""The Server-Sent Events stream of a job: replay, resume, live events, heartbeat, close."""

import json
import threading
import time

import numpy as np
import pytest
from api_helpers import ALICE, submit


def parse(text):
    """[(id, event, data)] of an SSE body, and its comment lines."""
    events, comments = [], []
    for block in text.split("\n\n"):
        fields = {}
        for line in block.splitlines():
            if line.startswith(":"):
                comments.append(line)
            else:
                name, _, value = line.partition(": ")
                fields[name] = value
        if fields:
            events.append((fields["id"], fields["event"], json.loads(fields["data"])))
    return events, comments


@pytest.fixture()
def finished(client, store):
    """A job with three events, the last one its final state."""
    jid = submit(client)["id"]
    ids = [
        store.add_event(jid, "generation", {"generation": 0, "best_objective": None}),
        store.add_event(jid, "generation", {"generation": 1, "best_objective": 70.5}),
        store.add_event(jid, "state", {"state": "succeeded"}),
    ]
    store.update_job(jid, state="succeeded")
    return jid, ids


def test_replay_of_a_finished_job_then_close(client, finished):
    jid, ids = finished
    r = client.get(f"/v1/jobs/{jid}/events", headers=ALICE)
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/event-stream")
    assert r.text.startswith(f"id: {ids[0]}\nevent: generation\ndata: {{")
    events, _ = parse(r.text)
    assert events == [
        (ids[0], "generation", {"generation": 0, "best_objective": None}),
        (ids[1], "generation", {"generation": 1, "best_objective": 70.5}),
        (ids[2], "state", {"state": "succeeded"}),
    ]


def test_resume_after_last_event_id(client, finished):
    jid, ids = finished
    for kwargs in ({"headers": {**ALICE, "Last-Event-ID": ids[0]}},
                   {"headers": ALICE, "params": {"last_event_id": ids[0]}}):  # fmt: skip
        events, _ = parse(client.get(f"/v1/jobs/{jid}/events", **kwargs).text)
        assert [e[0] for e in events] == ids[1:]
    r = client.get(f"/v1/jobs/{jid}/events", headers={**ALICE, "Last-Event-ID": ids[2]})
    assert (r.status_code, r.text) == (200, "")


def test_a_bad_last_event_id(client, finished):
    r = client.get(f"/v1/jobs/{finished[0]}/events", headers={**ALICE, "Last-Event-ID": "x"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["header", "Last-Event-ID"]


def test_a_final_job_without_a_final_event_closes_after_the_replay(client, store):
    jid = submit(client)["id"]
    eid = store.add_event(jid, "generation", {"generation": 0})
    store.update_job(jid, state="failed", error="boom")
    events, _ = parse(client.get(f"/v1/jobs/{jid}/events", headers=ALICE).text)
    assert events == [(eid, "generation", {"generation": 0})]


def reading_events(store, deadline: float = 60.0) -> None:
    """Until some client of the store's Redis waits in a blocking XREAD: the event stream is
    open and has sent all it had (a generous deadline, for a loaded machine)."""
    end = time.monotonic() + deadline
    while time.monotonic() < end:
        if any(c.get("cmd") == "xread" and "b" in c.get("flags", "")
               for c in store.r.client_list()):  # fmt: skip
            return
        time.sleep(0.01)
    raise AssertionError("no event stream started reading")


def test_live_events_arrive_and_the_final_state_closes_the_stream(client, store):
    """Events added while the stream waits for them (not replayed from before it opened)
    arrive in order, and the final state closes the stream."""
    jid = submit(client)["id"]

    def worker():
        reading_events(store)
        store.add_event(jid, "state", {"state": "running", "generation": 0})
        reading_events(store)
        store.add_event(jid, "generation", {"generation": 0})
        store.add_event(jid, "state", {"state": "failed", "error": "boom"})
        store.add_event(jid, "generation", {"generation": 99})  # after the end: not sent

    t = threading.Thread(target=worker)
    t.start()
    r = client.get(f"/v1/jobs/{jid}/events", headers=ALICE)
    t.join()
    events, _ = parse(r.text)
    assert [(k, d) for _, k, d in events] == [
        ("state", {"state": "running", "generation": 0}),
        ("generation", {"generation": 0}),
        ("state", {"state": "failed", "error": "boom"}),
    ]


def test_heartbeats_while_nothing_happens(make_client, store):
    """A quiet stream sends a ping every sse_heartbeat seconds and nothing else: three
    pings arrive (a generous deadline), no sooner than the interval apart."""
    client = make_client(sse_heartbeat=0.2)
    jid = submit(client)["id"]
    lines: list[str] = []
    pings: list[float] = []

    def read():
        with client.stream("GET", f"/v1/jobs/{jid}/events", headers=ALICE) as r:
            for line in r.iter_lines():
                lines.append(line)
                if line == ": ping":
                    pings.append(time.monotonic())
                    if len(pings) == 3:
                        break

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(timeout=60)
    assert not t.is_alive() and len(pings) == 3
    assert set(lines) == {": ping", ""}
    assert min(np.diff(pings)) >= 0.2 * 0.9  # never sooner than the interval


@pytest.mark.parametrize(
    "eid", ["99999999999999999999999-1", "1-18446744073709551616", "18446744073709551616",
            "18446744073709551615-18446744073709551615"],
)  # fmt: skip
def test_event_ids_outside_redis_range_are_refused(client, finished, eid):
    jid, _ = finished
    for kwargs in ({"headers": {**ALICE, "Last-Event-ID": eid}},
                   {"headers": ALICE, "params": {"last_event_id": eid}}):  # fmt: skip
        r = client.get(f"/v1/jobs/{jid}/events", **kwargs)
        assert r.status_code == 422, r.text
        assert "out of range" in r.json()["detail"]


def test_the_largest_usable_event_id_ends_a_finished_stream(client, finished):
    jid, _ = finished
    r = client.get(
        f"/v1/jobs/{jid}/events", headers={**ALICE, "Last-Event-ID": "18446744073709551615-0"}
    )
    assert (r.status_code, parse(r.text)[0]) == (200, [])
