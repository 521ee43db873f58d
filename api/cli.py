"""The full ``crdesign`` command: the in-process commands plus the service and its clients."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from api.client import Client, job_request, watch
from core.optim import ALGORITHMS, DEFAULT_ALGORITHM
from core.run.cli import add_commands, add_run_options, glue_vectors


def _fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


# ----------------------------------------------------------------- server processes
def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from worker import logs
    from worker.settings import get_settings

    settings = get_settings()
    proxies = settings.forwarded_allow_ips
    # open event streams must not hold a restart forever; the access log in the service's
    # format; the client a trusted proxy names, only when proxies are configured
    uvicorn.run(
        "api.main:app",
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        timeout_graceful_shutdown=5,
        log_config=logs.config(settings.json_logs, args.log_level),
        proxy_headers=proxies is not None,
        forwarded_allow_ips=proxies,
    )
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    from worker.celery_app import app, settings

    argv = [
        "worker",
        "--concurrency",
        str(args.concurrency),
        "-Q",
        "crdesign",
        "--loglevel",
        args.log_level,
        "--pool",
        args.pool,
        "--without-gossip",
        "--without-mingle",
    ]
    if settings.json_logs:
        argv.insert(0, "--quiet")  # no start-up banner: every line of the log is JSON
    if args.name:
        argv += ["--hostname", args.name]
    app.worker_main(argv)
    return 0


def _client(args: argparse.Namespace) -> Client:
    return Client(args.server, args.token)


def _job_request(args: argparse.Namespace, client: Client) -> dict[str, Any]:
    from core.run.front import parse_objectives

    return job_request(
        args.problem,
        client,
        algorithm=args.algorithm,
        seed=args.seed,
        mode=args.mode,
        population=args.population,
        generations=args.generations,
        allow_infeasible=args.allow_infeasible,
        objectives=parse_objectives(args.objectives) if args.objectives else None,
        alpha=args.alpha,
    )


def cmd_submit(args: argparse.Namespace) -> int:
    try:
        client = _client(args)
        req = _job_request(args, client)
        job = client.call("POST", "/v1/jobs", json=req)
    except (RuntimeError, ValueError, OSError) as exc:
        return _fail(str(exc))
    return _created(args, client, job)


def _created(args: argparse.Namespace, client: Client, job: dict[str, Any]) -> int:
    """A new job's id printed; with --watch, followed to its end (exit 0 if it succeeded)."""
    print(job["id"])
    if not args.watch:
        return 0
    try:
        job = watch(client, job["id"], quiet=args.quiet)
    except RuntimeError as exc:
        return _fail(str(exc))
    _print_job(job)
    return 0 if job["state"] == "succeeded" else 1


def _print_job(job: dict[str, Any]) -> None:
    print(
        f"job {job['id']}: {job['state']}, generation {job['generation']}/"
        f"{job['generations']}, evaluations {job['evaluations_done']}/"
        f"{job['evaluations_total']}",
        file=sys.stderr,
    )
    for c in job.get("counts") or []:  # a range job: one line per joint count
        b = c.get("best")
        value = (
            "none feasible yet"
            if not b
            else f"{b['objective']:.3f} {job['unit']}, reachability {100 * b['reachability']:.2f} %"
        )
        print(f"  {c['joints']} joints: {c['state']}, {value} (job {c['id']})", file=sys.stderr)
    if job.get("front_size") is not None:
        print(
            f"front: {job['front_size']} non-dominated feasible designs over "
            f"{', '.join(job['objectives'])}",
            file=sys.stderr,
        )
    best = job.get("best")
    if best:
        print(
            f"best feasible: {best['objective']:.3f}, reachability "
            f"{100 * best['reachability']:.2f} %",
            file=sys.stderr,
        )
        for name, v in best["lengths"].items():
            print(f"  {name:<6} {v:8.3f} cm", file=sys.stderr)
    if job.get("error"):
        print(f"error: {job['error']}", file=sys.stderr)


def cmd_status(args: argparse.Namespace) -> int:
    try:
        job = _client(args).call("GET", f"/v1/jobs/{args.job}")
    except RuntimeError as exc:
        return _fail(str(exc))
    if args.json:
        print(json.dumps(job))
    else:
        _print_job(job)
    return 0


def cmd_cancel(args: argparse.Namespace) -> int:
    try:
        job = _client(args).call("POST", f"/v1/jobs/{args.job}/cancel")
    except RuntimeError as exc:
        return _fail(str(exc))
    _print_job(job)
    return 0


def cmd_resume(args: argparse.Namespace) -> int:
    body = {} if args.generations is None else {"generations": args.generations}
    try:
        client = _client(args)
        job = client.call("POST", f"/v1/jobs/{args.job}/resume", json=body)
    except RuntimeError as exc:
        return _fail(str(exc))
    return _created(args, client, job)


def cmd_result(args: argparse.Namespace) -> int:
    from core.run import write_report_files

    try:
        result = _client(args).call("GET", f"/v1/jobs/{args.job}/result")
    except RuntimeError as exc:
        return _fail(str(exc))
    out_dir = args.out or f"runs/job-{args.job}"
    if "front" in result:  # a front job
        from core.run.front import write_front_files

        write_front_files(result, Path(out_dir))
        print(f"front written to {out_dir}/")
        return 0
    if "by_joints" in result:  # a range job: its summary (each count's report: its own job)
        from core.run.counts import plot_counts

        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "result.json").write_text(json.dumps(result, indent=1))
        plot_counts(result, Path(out_dir) / "joint_counts.png")
        print(f"summary written to {out_dir}/ (each count's report: crdesign result on its job)")
        return 0
    out = write_report_files(result, out_dir)
    print(f"report written to {out}/")
    return 0


def cmd_local(args: argparse.Namespace) -> int:
    import signal

    from api.local import MAXMEMORY, Service, read_tokens

    try:
        tokens, tokens_file = read_tokens(args.tokens, args.token)
    except ValueError as exc:
        return _fail(str(exc))

    class Stop(Exception):
        pass

    def stop(signum: int, _frame: object) -> None:
        raise Stop(signal.Signals(signum).name)

    # handlers of our own: a shell starts a background job with SIGINT ignored, and Python
    # then installs no KeyboardInterrupt for it
    signals = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    for sig in signals:
        signal.signal(sig, stop)
    svc = Service(
        Path(args.dir),
        args.workers,
        tokens=tokens,
        tokens_file=tokens_file,
        maxmemory=args.redis_maxmemory or MAXMEMORY,
    )
    svc.api_port = args.port
    try:
        svc.start()
        owners = ", ".join(sorted(set(tokens.values())))
        sign_in = f"token {next(iter(tokens))}" if len(tokens) == 1 else f"owners {owners}"
        print(
            f"crdesign is up: the web page is at {svc.url}/ (sign in with a token; API "
            f"docs at {svc.url}/docs); {sign_in}; {args.workers} workers, Redis on "
            f"{svc.redis.url}, logs in {svc.logs}. Ctrl-C or SIGTERM stops it.",
            file=sys.stderr,
            flush=True,
        )
        while True:
            for line in svc.supervise():
                print(f"crdesign local: {line}", file=sys.stderr, flush=True)
            time.sleep(0.5)
    except Stop as why:
        print(f"crdesign local: {why}: stopping", file=sys.stderr, flush=True)
    finally:
        for sig in signals:  # one stop at a time
            signal.signal(sig, signal.SIG_IGN)
        svc.stop(grace=10.0)
    return 0


def cmd_soak(args: argparse.Namespace) -> int:
    from api.soak import soak

    result = soak(args.minutes, args.workers, args.fault_every, args.seed)
    print(json.dumps(result, indent=2))
    ok = result["identical_results"] and result["all_alive_at_the_end"]
    return 0 if ok else 1


def cmd_bench_service(args: argparse.Namespace) -> int:
    from api.bench_service import memory, run

    if args.memory:
        print(json.dumps(memory(args.population, args.generations), indent=2))
        return 0
    if args.rounds < 1:
        print("error: --rounds must be at least 1", file=sys.stderr)
        return 2
    result = run(
        args.population,
        args.generations,
        pool=args.pool,
        rounds=args.rounds,
        algorithm=args.algorithm,
    )
    print(json.dumps(result, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="crdesign", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    add_commands(sub)

    lo = sub.add_parser("local", help="run redis-server, the API and workers here (no Docker)")
    lo.add_argument("--workers", type=int, default=2)
    lo.add_argument("--port", type=int, default=8000)
    lo.add_argument("--token", help="one API token, for owner 'local' (default change-me-local)")
    lo.add_argument(
        "--tokens",
        metavar="JSON_OR_FILE",
        help='tokens -> owners as a JSON object (\'{"tok-a": "alice"}\') or a JSON file of one',
    )
    lo.add_argument("--dir", default="runs/local", help="Redis data and logs")
    lo.add_argument(
        "--redis-maxmemory",
        help="redis-server's maxmemory, e.g. 2gb (default 1gb, as docker-compose.yml; "
        "noeviction: a full Redis refuses writes with 503)",
    )
    lo.set_defaults(func=cmd_local)

    so = sub.add_parser(
        "soak",
        help="the service here under mixed load from three owners, a fault every few minutes "
        "(prints JSON; exit 1 unless every job ended with its in-process result)",
    )
    so.add_argument("--minutes", type=float, default=30.0)
    so.add_argument("--workers", type=int, default=2)
    so.add_argument("--fault-every", type=float, default=180.0, help="seconds (default 180)")
    so.add_argument("--seed", type=int, default=0)
    so.set_defaults(func=cmd_soak)

    bs = sub.add_parser("bench-service", help="service vs in-process wall time, 2 vs 1 worker")
    bs.add_argument("--population", type=int, default=100)
    bs.add_argument("--generations", type=int, default=20)
    bs.add_argument("--pool", choices=("prefork", "solo"), default="prefork")
    bs.add_argument("--rounds", type=int, default=1, help="repeat and report medians")
    bs.add_argument("--algorithm", choices=list(ALGORITHMS), default=DEFAULT_ALGORITHM)
    bs.add_argument(
        "--memory",
        action="store_true",
        help="instead: Redis bytes per finished job, before and after its compaction",
    )
    bs.set_defaults(func=cmd_bench_service)

    s = sub.add_parser("serve", help="run the HTTP API (uvicorn)")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--log-level", default="info")
    s.set_defaults(func=cmd_serve)

    w = sub.add_parser("worker", help="run a Celery worker that evaluates designs")
    w.add_argument("--concurrency", type=int, default=1)
    w.add_argument("--name", help="worker host name (default: celery's)")
    w.add_argument(
        "--pool",
        choices=("prefork", "solo"),
        default="prefork",
        help="prefork enforces the evaluation time limit; solo runs tasks in this process",
    )
    w.add_argument("--log-level", default="info")
    w.set_defaults(func=cmd_worker)

    def client_args(c: argparse.ArgumentParser) -> None:
        c.add_argument("--server", default="http://127.0.0.1:8000")
        c.add_argument("--token", required=True, help="API token (Authorization: Bearer)")

    sb = sub.add_parser("submit", help="submit a job to a crdesign server")
    sb.add_argument("problem", help="built-in problem name or problem spec file (YAML/JSON)")
    add_run_options(sb)
    client_args(sb)
    sb.add_argument(
        "--objectives",
        help="a front instead of one best: two or three of total_length, total_min_torque, "
        "reach (e.g. total_length,reach), searched with NSGA-II",
    )
    sb.add_argument(
        "--alpha",
        type=float,
        help="with --objectives: the lowest reachability on the front, percent (default the "
        "problem's)",
    )
    sb.add_argument("--watch", action="store_true", help="follow the job's progress to its end")
    sb.add_argument("--quiet", action="store_true", help="no progress bar")
    sb.set_defaults(func=cmd_submit)

    st = sub.add_parser("status", help="a job's state and progress")
    st.add_argument("job")
    st.add_argument("--json", action="store_true")
    client_args(st)
    st.set_defaults(func=cmd_status)

    ca = sub.add_parser("cancel", help="stop a job (a run keeps its best so far)")
    ca.add_argument("job")
    client_args(ca)
    ca.set_defaults(func=cmd_cancel)

    rs = sub.add_parser(
        "resume",
        help="continue a cancelled run, or run a succeeded one longer (prints the new job's id)",
    )
    rs.add_argument("job")
    rs.add_argument(
        "--generations",
        type=int,
        help="the run's total generations (default: a cancelled run's own; needed to run a "
        "succeeded one longer)",
    )
    rs.add_argument("--watch", action="store_true", help="follow the new job to its end")
    rs.add_argument("--quiet", action="store_true", help="no progress bar")
    client_args(rs)
    rs.set_defaults(func=cmd_resume)

    r = sub.add_parser(
        "result", help="download a finished job's report (a cancelled run's: its best so far)"
    )
    r.add_argument("job")
    r.add_argument("--out", help="report folder (default runs/job-ID)")
    client_args(r)
    r.set_defaults(func=cmd_result)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(glue_vectors(sys.argv[1:] if argv is None else argv))
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
