"""The HTTP client of a crdesign server: calls, job requests and following a job's events.

Shared by the ``crdesign`` commands that talk to a server and by the service benchmark.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from worker.states import FINAL


class Client:
    """A bearer-token session with one server; call() raises RuntimeError with the server's
    status and detail for any 4xx or 5xx answer, and names the server when it cannot be
    reached."""

    def __init__(self, server: str, token: str):
        import httpx

        self.base = server.rstrip("/")
        self.http = httpx.Client(
            base_url=self.base, headers={"Authorization": f"Bearer {token}"}, timeout=60
        )

    def call(self, method: str, path: str, **kw: Any) -> Any:
        import httpx

        try:
            r = self.http.request(method, path, **kw)
        except httpx.HTTPError as exc:
            raise RuntimeError(f"cannot reach {self.base}: {exc}") from None
        if r.status_code >= 400:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            raise RuntimeError(f"{method} {path}: {r.status_code} {detail}")
        return r.json()


def job_request(
    problem: str,
    client: Client,
    *,
    algorithm: str,
    seed: int = 0,
    mode: str = "fast",
    population: int | None = None,
    generations: int | None = None,
    allow_infeasible: bool = False,
    objectives: list[str] | None = None,
    alpha: float | None = None,
) -> dict[str, Any]:
    """The POST /v1/jobs body for a built-in name or a problem file; every file the problem
    names (its workspace's, its obstacles') is uploaded first and named by its id, with the
    file's placement block kept. population and generations left out take the problem's
    defaults on the server. A problem whose joint count is a range is sent with its range
    (the server runs one job per count); objectives (and alpha) ask for a front."""
    from core.problem.builtins import NAMES
    from core.spec import ProblemSpec, load_spec
    from core.spec.counts import count_specs, joint_range
    from core.spec.load import read_problem_file

    per_count = count_specs(problem)
    if per_count is not None:
        # the fewest count's problem for the files to upload, the range put back as given
        spec = per_count[min(per_count)]
        base_dir = spec._base_dir or Path.cwd()
        path = Path(problem).expanduser()
        raw = read_problem_file(path if path.is_file() else _range_file(problem))
        spans = joint_range(raw)
        assert spans is not None
        body = spec.model_dump(mode="json", exclude_none=True)
        body["robot"]["joints"] = spans.model_dump(mode="json")
        body["name"] = raw.get("name", "custom")
    elif problem in NAMES:
        spec = ProblemSpec.builtin(problem)
        base_dir = Path.cwd()
    else:
        spec = load_spec(problem)
        base_dir = Path(problem).resolve().parent
    if per_count is None:
        body = spec.model_dump(mode="json", exclude_none=True)
    ws = body["workspace"]
    name = ws.pop("file", None) or ws.pop("stl", None)
    if name is not None:
        ws["id"] = upload(client, base_dir / name, ws, pitch=spec.workspace.pitch)
    for i, obstacle in enumerate(body.get("obstacles") or []):
        name = obstacle.pop("file", None)
        if name is not None:
            # an obstacle is placed by its own block in the job: the upload keeps the file
            try:
                obstacle["id"] = upload(client, base_dir / name, {})
            except RuntimeError as exc:
                raise RuntimeError(f"obstacles.{i}.file {name}: {exc}") from exc
    req: dict[str, Any] = {"problem": body, "algorithm": algorithm, "seed": seed, "mode": mode}
    if population:
        req["population"] = population
    if generations:
        req["generations"] = generations
    if allow_infeasible:
        req["allow_infeasible"] = True
    if objectives:
        req["objectives"] = list(objectives)
        if algorithm is None:  # a front is NSGA-II's
            del req["algorithm"]
    if alpha is not None:
        req["alpha"] = alpha
    return req


def _range_file(name: str) -> Path:
    from core.spec.counts import BUILTINS

    return BUILTINS[name]


PLACEMENT = ("units", "scale", "rotation", "translation")


def upload(
    client: Client, path: Path, placement: dict[str, Any], pitch: float | None = None
) -> str:
    """POST /v1/workspaces with a file and its placement block (units, scale, rotation,
    translation, as a problem file gives them, and its surface block when it has one); the
    upload's id."""
    data = {
        k: json.dumps(v) if isinstance(v, list) else str(v)
        for k in PLACEMENT
        if (v := placement.get(k)) is not None
    }
    if pitch is not None:
        data["pitch"] = str(pitch)
    if placement.get("surface") is not None:
        # surface targets: a thin part that has no voxel at the pitch uploads too
        data["surface"] = json.dumps(placement["surface"])
    try:
        fh = path.open("rb")
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror}") from exc
    with fh:
        answer = client.call(
            "POST",
            "/v1/workspaces",
            files={"file": (path.name, fh, "application/octet-stream")},
            data=data,
        )
    return str(answer["id"])


def watch(client: Client, jid: str, quiet: bool = False) -> dict[str, Any]:
    """Follow a job's event stream to its end (resuming after drops) with a progress bar."""
    import httpx
    from tqdm import tqdm

    job = client.call("GET", f"/v1/jobs/{jid}")
    per_count = job.get("counts")  # a range job: its counts' jobs end one by one
    bar = tqdm(
        total=job["generations"] if per_count is None else len(per_count),
        unit="gen" if per_count is None else "count",
        file=sys.stderr,
        disable=quiet,
    )
    last_id = None
    t0 = time.time()
    failures = 0
    state = job["state"]
    while state not in FINAL:
        headers: dict[str, str] = {"Last-Event-ID": last_id} if last_id else {}
        try:
            with client.http.stream(
                "GET",
                f"/v1/jobs/{jid}/events",
                headers=headers,
                timeout=httpx.Timeout(60, read=120),
            ) as r:
                r.raise_for_status()
                event: dict[str, str] = {}
                for line in r.iter_lines():
                    if line.startswith(":"):
                        continue
                    if line:
                        key, _, value = line.partition(":")
                        event[key] = value.strip()
                        continue
                    last_id = event.get("id", last_id)
                    data = json.loads(event.get("data", "{}"))
                    if event.get("event") == "generation":
                        bar.n = data["generation"] + 1
                        evals = (data["generation"] + 1) * job["population"]
                        best = data.get("best_objective")
                        if "front_size" in data:  # a front job's generation
                            what = f"front {data['front_size']} designs"
                        else:
                            what = f"best feasible {'none yet' if best is None else f'{best:.2f}'}"
                        bar.set_postfix_str(
                            f"{evals / max(time.time() - t0, 1e-9):.0f} evals/s, {what}"
                        )
                        bar.refresh()
                    elif event.get("event") == "count":  # a range job's count has ended
                        bar.n += 1
                        bar.set_postfix_str(f"{data['joints']} joints {data['state']}")
                        bar.refresh()
                    elif event.get("event") == "state":
                        state = data["state"]
                    event = {}
            failures = 0
        except (httpx.HTTPError, RuntimeError) as exc:
            failures += 1
            if failures > 30:
                raise RuntimeError(f"lost the event stream: {exc}") from exc
            time.sleep(min(2.0, 0.2 * failures))  # the server may be restarting
        if state not in FINAL:
            state = client.call("GET", f"/v1/jobs/{jid}")["state"]
    bar.close()
    return client.call("GET", f"/v1/jobs/{jid}")
