"""The deployment files (compose, Dockerfile, k8s manifests) agree with the service's processes."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
from pathlib import Path
from urllib.parse import urlsplit

import pytest
import yaml
from compose_harness import compose_command

from worker.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = ROOT / "deploy" / "Dockerfile"
STANDIN_OVERRIDE = ROOT / "deploy" / "standin" / "docker-compose.standin.yml"
SHARED_REDIS = ROOT / "deploy" / "docker-compose.redis-shared.yml"
K8S = ROOT / "deploy" / "k8s"
DEPLOY_DOC = ROOT / "docs" / "DEPLOY.md"
LOCK = ROOT / "deploy" / "requirements.lock"
LOCK_INPUT = ROOT / "deploy" / "requirements.in"
PYPROJECT = ROOT / "pyproject.toml"

# The processes as the system tests start them.
API_COMMAND = ["crdesign", "serve", "--host", "0.0.0.0", "--port", "8000"]
WORKER_COMMAND = ["crdesign", "worker", "--concurrency", "1"]
FLOWER_COMMAND = ["celery", "-A", "worker.celery_app:app", "flower", "--port=5555"]
PYTHON_SERVICES = ("api", "worker", "flower")
EVAL_TIME_LIMIT = Settings.model_fields["eval_time_limit"].default  # s


def argv(command: str | list) -> list[str]:
    return shlex.split(command) if isinstance(command, str) else [str(a) for a in command]


def option(args: list[str], name: str) -> str | None:
    """The value after ``name`` in an argument list (None if absent)."""
    return args[args.index(name) + 1] if name in args[:-1] else None


def seconds(duration: str | float) -> float:
    """A compose duration ("330s", "5m30s", or a bare number of seconds) in seconds."""
    if isinstance(duration, int | float):
        return float(duration)
    unit = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}
    parts = re.findall(r"(\d+(?:\.\d+)?)(us|ms|s|m|h)", duration)
    assert parts and "".join(v + u for v, u in parts) == duration, f"bad duration {duration!r}"
    return sum(float(v) * unit[u] for v, u in parts)


def shell_default(value: object) -> str:
    """The value compose uses when no variable is set in the shell: ``${X:-d}`` -> d."""
    return re.sub(r"\$\{\w+:?-([^}]*)\}", r"\1", str(value))


def interpolate(value: object, shell: dict[str, str]) -> str:
    """``value`` as compose reads it with these variables in the shell: ``${X}``, ``${X:-d}``
    and ``${X:?message}`` (an error when X is unset or empty)."""

    def one(m: re.Match) -> str:
        name, op, arg = m.group(1), m.group(2), m.group(3)
        if shell.get(name):
            return shell[name]
        if op == ":?":
            raise ValueError(f"{name}: {arg}")
        return arg if op == ":-" else ""

    return re.sub(r"\$\{(\w+)(?:(:-|:\?)([^}]*))?\}", one, str(value))


# ----------------------------------------------------------------------------- compose


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


@pytest.fixture(scope="module")
def services(compose) -> dict:
    return compose["services"]


def environment(service: dict) -> dict:
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) if "=" in item else (item, None) for item in env)
    return env


def test_compose_defines_the_services(services):
    assert set(services) >= {"redis", "api", "worker", "flower"}


def test_compose_redis_keeps_everything(compose, services):
    redis = services["redis"]
    assert redis["image"] == "redis:7"
    args = argv(redis["command"])
    assert args[0] == "redis-server"
    assert option(args, "--appendonly") == "yes"
    assert option(args, "--maxmemory-policy") == "noeviction"
    # PONG or unhealthy: `redis-cli ping` alone exits 0 on NOAUTH (a wrong or missing password)
    kind, check = redis["healthcheck"]["test"]
    assert (kind, check) == ("CMD-SHELL", "redis-cli ping | grep -qx PONG")
    password = "${CRDESIGN_REDIS_PASSWORD:?set CRDESIGN_REDIS_PASSWORD}"
    assert option(args, "--requirepass") == password
    assert redis["environment"] == {"REDISCLI_AUTH": password}  # what redis-cli reads
    mounts = [str(v).split(":") for v in redis["volumes"]]
    named = [m[0] for m in mounts if len(m) >= 2 and m[1] == "/data"]
    assert named and named[0] in (compose.get("volumes") or {}), "/data must be a named volume"
    assert "ports" not in redis, "only the stack's containers reach Redis"


def test_local_stack_redis_persists_as_compose_does(services, tmp_path):
    """The local stack (system tests, bench-service) runs Redis with compose's persistence
    options: every option compose sets has the same value, and the local stack sets no
    other persistence option (an fsync on every write made the local service slower)."""
    from api.local import RedisServer

    # the password and maxmemory as compose passes them with no setting in the shell
    compose_args = [shell_default(a) for a in argv(services["redis"]["command"])[1:]]
    at = compose_args.index("--requirepass")
    del compose_args[at : at + 2]  # the local stack's Redis is on loopback, without a password
    local_args = RedisServer(tmp_path).command()[1:]
    compose_opts = dict(zip(compose_args[::2], compose_args[1::2], strict=True))
    local_opts = dict(zip(local_args[::2], local_args[1::2], strict=True))
    assert compose_opts == {"--appendonly": "yes", "--maxmemory-policy": "noeviction",
                            "--maxmemory": "1gb"}  # fmt: skip
    assert {k: local_opts.get(k) for k in compose_opts} == compose_opts
    # only a private port, loopback, a temp dir and no RDB snapshots on top of compose's
    assert set(local_opts) - set(compose_opts) == {"--port", "--bind", "--dir", "--save"}
    assert local_opts["--bind"] == "127.0.0.1" and local_opts["--save"] == ""


def test_compose_commands(services):
    assert argv(services["api"]["command"]) == API_COMMAND
    assert argv(services["worker"]["command"]) == WORKER_COMMAND
    assert argv(services["flower"]["command"]) == FLOWER_COMMAND


def test_compose_one_image_built_from_the_dockerfile(services):
    images = set()
    for name in PYTHON_SERVICES:
        build = services[name]["build"]
        assert (COMPOSE.parent / build["context"] / build["dockerfile"]).resolve() == DOCKERFILE
        images.add(services[name]["image"])
    assert len(images) == 1


def test_compose_image_name_is_a_setting_with_a_pinned_tag(services):
    """CRDESIGN_IMAGE names the image compose builds and runs; by default the project's
    version, so a build never overwrites another crdesign:latest on the host."""
    version = re.search(r'^version = "([^"]+)"', PYPROJECT.read_text(), re.M)
    assert version
    for name in PYTHON_SERVICES:
        assert services[name]["image"] == "${CRDESIGN_IMAGE:-crdesign:" + version[1] + "}"


def test_compose_bounds_every_service(services):
    """Memory and CPU limits (mem_limit and cpus: Compose 1.29 honours these, deploy.resources
    only with --compatibility) and rotated logs on every container."""
    for name, service in services.items():
        assert re.fullmatch(r"\d+[mg]", shell_default(service["mem_limit"])), name
        assert 0 < float(shell_default(service["cpus"])) <= 1, name  # runs on a 1-CPU host too
        logging = service["logging"]
        assert logging["driver"] == "json-file", name
        assert shell_default(logging["options"]["max-size"]) == "10m", name
        assert shell_default(logging["options"]["max-file"]) == "5", name
    # maxmemory below the container's memory: room for an AOF rewrite's copy-on-write
    redis_args = argv(services["redis"]["command"])
    assert shell_default(option(redis_args, "--maxmemory")) == "1gb"
    assert shell_default(services["redis"]["mem_limit"]) == "2g"
    # the API's builders fit in its memory limit (docs/DEPLOY.md, CRDESIGN_BUILD_MEMORY_MB)
    env = environment(services["api"])
    builders = int(shell_default(env["CRDESIGN_BUILD_MEMORY_MB"]))
    limit_mb = int(shell_default(services["api"]["mem_limit"]).rstrip("g")) * 1024
    assert Settings.model_fields["build_workers"].default * builders < limit_mb


def test_compose_ports_and_start_order(services):
    # the API on the host's loopback unless CRDESIGN_BIND says otherwise; Flower (no
    # authentication) on the loopback always
    assert services["api"]["ports"] == [
        "${CRDESIGN_BIND:-127.0.0.1}:${CRDESIGN_API_PORT:-8000}:8000"
    ]
    assert [shell_default(p) for p in services["flower"]["ports"]] == ["127.0.0.1:5555:5555"]
    for name in PYTHON_SERVICES:
        assert services[name]["depends_on"]["redis"]["condition"] == "service_healthy", name


def test_compose_worker_scales_and_drains(services):
    worker = services["worker"]
    assert "container_name" not in worker, "a fixed container name prevents --scale worker=N"
    assert worker["restart"] == "unless-stopped"
    grace = seconds(worker["stop_grace_period"])
    limit = float(shell_default(environment(worker)["CRDESIGN_EVAL_TIME_LIMIT"]))
    assert grace > max(limit, EVAL_TIME_LIMIT)


def test_compose_environment(services):
    envs = [environment(services[name]) for name in PYTHON_SERVICES]
    assert all(env == envs[0] for env in envs), "every process reads the same settings"
    env = envs[0]
    url = urlsplit(interpolate(env["CRDESIGN_REDIS_URL"], {"CRDESIGN_REDIS_PASSWORD": "pw"}))
    assert (url.scheme, url.hostname, url.port, url.password) == ("redis", "redis", 6379, "pw")
    with pytest.raises(ValueError, match="CRDESIGN_REDIS_PASSWORD"):
        interpolate(env["CRDESIGN_REDIS_URL"], {})  # compose refuses to start without one
    # no tokens in the file: from the shell or .env (None: passed through when set there)
    assert env["CRDESIGN_API_TOKENS"] is None and env["CRDESIGN_API_TOKENS_FILE"] is None
    assert env["CRDESIGN_ENVIRONMENT"] == "${CRDESIGN_ENVIRONMENT:-production}"


def service_settings(monkeypatch, env: dict) -> Settings:
    """The settings a process started with exactly ``env`` reads."""
    for name in Settings.model_fields:
        monkeypatch.delenv(f"CRDESIGN_{name.upper()}", raising=False)
    for name, value in env.items():
        if value is not None:
            monkeypatch.setenv(name, str(value))
    return Settings()


def compose_env(service: dict, shell: dict[str, str]) -> dict[str, str | None]:
    """The service's environment as compose gives it, these variables set in the shell."""
    return {
        k: shell.get(k) if v is None else interpolate(v, shell)
        for k, v in environment(service).items()
    }


def test_compose_environment_fails_closed(services, monkeypatch):
    """Finding 1 of issue 27: with nothing set the stack was in development mode with known
    tokens. Now it is production, which refuses to start on placeholder tokens or none."""
    shell = {"CRDESIGN_REDIS_PASSWORD": "pw"}
    placeholders = json.dumps({"change-me-alice": "alice", "change-me-bob": "bob"})
    for tokens in ({}, {"CRDESIGN_API_TOKENS": placeholders}):
        with pytest.raises(ValueError, match="production needs real API tokens"):
            service_settings(monkeypatch, compose_env(services["api"], {**shell, **tokens}))
    real = {"CRDESIGN_API_TOKENS": json.dumps({"x" * 32: "alice"})}
    settings = service_settings(monkeypatch, compose_env(services["api"], {**shell, **real}))
    assert settings.environment == "production" and settings.api_tokens == {"x" * 32: "alice"}
    assert settings.visibility_timeout > settings.eval_time_limit
    # development only when asked for, by name
    dev = {**shell, "CRDESIGN_ENVIRONMENT": "development"}
    settings = service_settings(monkeypatch, compose_env(services["api"], dev))
    assert (settings.environment, settings.api_tokens) == ("development", {"change-me-dev": "dev"})


@pytest.mark.parametrize(
    "files",
    [[COMPOSE], [COMPOSE, STANDIN_OVERRIDE], [COMPOSE, SHARED_REDIS]],
    ids=["shipped", "standin", "shared-redis"],
)
def test_compose_config_with_docker_cli(files):
    """`docker compose config` validates against the compose schema; it needs no daemon."""
    if shutil.which("docker") is None and shutil.which("docker-compose") is None:
        pytest.skip("no docker CLI")
    try:
        compose = compose_command()
    except (RuntimeError, FileNotFoundError, subprocess.TimeoutExpired):
        pytest.skip("neither docker compose nor docker-compose is installed")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CRDESIGN_", "COMPOSE_"))}
    env.update(CRDESIGN_BASE_IMAGE="base:1", CRDESIGN_REDIS_IMAGE="redis:1",
               CRDESIGN_REDIS_SHARED_BIND="10.0.0.5")  # fmt: skip
    args = [a for f in files for a in ("-f", str(f))]

    def config(**shell: str) -> subprocess.CompletedProcess:
        try:
            return subprocess.run([*compose, *args, "config"], capture_output=True, text=True,
                                  timeout=60, cwd=ROOT, env={**env, **shell})  # fmt: skip
        except subprocess.TimeoutExpired:
            pytest.skip("docker compose did not answer")

    done = config(CRDESIGN_REDIS_PASSWORD="pw")
    if done.returncode != 0 and "daemon" in done.stderr.lower():
        pytest.skip(f"docker compose needs a daemon here: {done.stderr.strip()}")
    assert done.returncode == 0, done.stderr
    # whatever files are merged: production, the API on loopback, the pinned image
    merged = yaml.safe_load(done.stdout)["services"]
    for name in PYTHON_SERVICES:
        assert merged[name]["environment"]["CRDESIGN_ENVIRONMENT"] == "production", name
        assert merged[name]["image"] == "crdesign:0.1.0", name
    (port,) = merged["api"]["ports"]
    # Compose 1.29 prints "127.0.0.1:8000:8000/tcp", Compose 2 the long syntax
    host_ip = port.split(":")[0] if isinstance(port, str) else port["host_ip"]
    assert host_ip == "127.0.0.1"
    # Redis published only where the several-hosts file is merged, on the address given
    ports = merged["redis"].get("ports", [])
    if SHARED_REDIS in files:
        (port,) = ports
        assert port in ("10.0.0.5:6379:6379/tcp", {"host_ip": "10.0.0.5", "mode": "ingress",
                        "protocol": "tcp", "published": "6379", "target": 6379})  # fmt: skip
    else:
        assert ports == []
    # no Redis password, no stack
    done = config()
    assert done.returncode != 0 and "set CRDESIGN_REDIS_PASSWORD" in done.stderr


def test_standin_override_swaps_only_images():
    """The stand-in override changes images and build arguments, nothing a user runs."""
    override = yaml.safe_load(STANDIN_OVERRIDE.read_text())["services"]
    shipped = yaml.safe_load(COMPOSE.read_text())["services"]
    assert set(override) == set(shipped)
    assert set(override.pop("redis")) == {"image"}
    for name, service in override.items():
        assert set(service) == {"build"}, name  # the image's name stays the shipped setting
        assert set(service["build"]) == {"args", "network"}, name
        assert set(service["build"]["args"]) == {"BASE_IMAGE"}, name
    assert os.access(STANDIN_OVERRIDE.parent / "build-images.sh", os.X_OK)


# ----------------------------------------------------------------------------- Kubernetes


@pytest.fixture(scope="module")
def manifests() -> list[tuple[Path, dict]]:
    files = sorted(K8S.rglob("*.yaml")) + sorted(K8S.rglob("*.yml"))
    assert files, "no manifests in deploy/k8s/"
    return [(f, doc) for f in files for doc in yaml.safe_load_all(f.read_text()) if doc]


def find(manifests, kind: str, name: str) -> dict:
    found = [d for _, d in manifests if d["kind"] == kind and d["metadata"]["name"] == name]
    assert len(found) == 1, f"expected one {kind} {name}, found {len(found)}"
    return found[0]


def container(deployment: dict) -> dict:
    (c,) = deployment["spec"]["template"]["spec"]["containers"]
    return c


def k8s_command(c: dict) -> list[str]:
    return argv(c.get("command", [])) + argv(c.get("args", []))


def test_k8s_documents_are_named_and_namespace_less(manifests):
    for path, doc in manifests:
        where = f"{path.relative_to(ROOT)}: {doc.get('kind')}"
        assert doc.get("apiVersion") and doc.get("kind"), where
        assert doc.get("metadata", {}).get("name"), where
        assert "namespace" not in doc["metadata"], where


def test_k8s_selectors_match_pod_labels(manifests):
    pods = {}
    for _, doc in manifests:
        if doc["kind"] in ("Deployment", "StatefulSet"):
            labels = doc["spec"]["template"]["metadata"]["labels"]
            assert doc["spec"]["selector"]["matchLabels"].items() <= labels.items()
            pods[doc["metadata"]["name"]] = (labels, container(doc))
    for _, svc in (m for m in manifests if m[1]["kind"] == "Service"):
        selected = [
            c for labels, c in pods.values() if svc["spec"]["selector"].items() <= labels.items()
        ]
        assert selected, f"Service {svc['metadata']['name']} selects no pods"
        ports = {p.get("name") for p in selected[0]["ports"]} | {
            p["containerPort"] for p in selected[0]["ports"]
        }
        for port in svc["spec"]["ports"]:
            assert port.get("targetPort", port["port"]) in ports, svc["metadata"]["name"]


def test_k8s_commands_match_compose(manifests):
    api = container(find(manifests, "Deployment", "crdesign-api"))
    worker = container(find(manifests, "Deployment", "crdesign-worker"))
    assert k8s_command(api) == API_COMMAND
    assert k8s_command(worker) == WORKER_COMMAND
    assert api["image"] == worker["image"]


def test_k8s_api(manifests):
    api = find(manifests, "Deployment", "crdesign-api")
    assert api["spec"]["replicas"] == 2
    c = container(api)
    assert c["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert c["livenessProbe"]["httpGet"]["path"] == "/healthz"
    assert 8000 in {p["containerPort"] for p in c["ports"]}
    (tokens,) = [e for e in c.get("env", []) if e["name"] == "CRDESIGN_API_TOKENS"]
    assert tokens["valueFrom"]["secretKeyRef"]["name"] == "crdesign-tokens"
    find(manifests, "Service", "crdesign-api")


def test_k8s_worker(manifests):
    worker = find(manifests, "Deployment", "crdesign-worker")
    assert worker["spec"]["replicas"] == 4
    pod = worker["spec"]["template"]["spec"]
    config = find(manifests, "ConfigMap", "crdesign-config")["data"]
    limit = float(config.get("CRDESIGN_EVAL_TIME_LIMIT", EVAL_TIME_LIMIT))
    assert pod["terminationGracePeriodSeconds"] > max(limit, EVAL_TIME_LIMIT)
    resources = container(worker)["resources"]
    assert str(resources["requests"]["cpu"]) == "1"
    assert resources["requests"]["memory"] == "1Gi"
    assert resources["limits"]["memory"] == "1536Mi"


def test_k8s_redis(manifests):
    redis = find(manifests, "Deployment", "redis")
    c = container(redis)
    args = k8s_command(c)
    assert option(args, "--appendonly") == "yes"
    assert option(args, "--maxmemory-policy") == "noeviction"
    (mount,) = [m for m in c["volumeMounts"] if m["mountPath"] == "/data"]
    pod = redis["spec"]["template"]["spec"]
    (volume,) = [v for v in pod["volumes"] if v["name"] == mount["name"]]
    find(manifests, "PersistentVolumeClaim", volume["persistentVolumeClaim"]["claimName"])
    assert redis["spec"]["replicas"] == 1
    assert redis["spec"]["strategy"]["type"] == "Recreate", "never two writers on one AOF"
    # the service's Redis URL names this Service
    url = urlsplit(find(manifests, "ConfigMap", "crdesign-config")["data"]["CRDESIGN_REDIS_URL"])
    service = find(manifests, "Service", url.hostname)
    assert url.port in {p["port"] for p in service["spec"]["ports"]}


def test_k8s_config_and_secret_references_resolve(manifests):
    for name in ("crdesign-api", "crdesign-worker"):
        c = container(find(manifests, "Deployment", name))
        for source in c.get("envFrom", []):
            find(manifests, "ConfigMap", source["configMapRef"]["name"])
        for e in c.get("env", []):
            ref = e.get("valueFrom", {}).get("secretKeyRef")
            if ref:
                secret = find(manifests, "Secret", ref["name"])
                assert ref["key"] in {**secret.get("data", {}), **secret.get("stringData", {})}


def test_k8s_secret_example_is_a_placeholder_applied_apart(manifests):
    (path,) = [p for p, d in manifests if d["kind"] == "Secret"]
    assert path.parent != K8S, "kubectl apply -f deploy/k8s/ must not overwrite real tokens"
    assert "replace" in path.read_text().lower()
    tokens = json.loads(
        find(manifests, "Secret", "crdesign-tokens")["stringData"]["CRDESIGN_API_TOKENS"]
    )
    # production (the ConfigMap's setting) refuses these, so the example cannot go live unedited
    assert tokens and all(t.startswith("change-me") for t in tokens)
    config = find(manifests, "ConfigMap", "crdesign-config")["data"]
    assert config["CRDESIGN_ENVIRONMENT"] == "production"


def test_k8s_environment_refuses_the_example_tokens(manifests, monkeypatch):
    config = find(manifests, "ConfigMap", "crdesign-config")["data"]
    secret = find(manifests, "Secret", "crdesign-tokens")["stringData"]
    with pytest.raises(ValueError, match="production needs real API tokens"):
        service_settings(monkeypatch, {**config, **secret})
    real = {"CRDESIGN_API_TOKENS": json.dumps({"x" * 32: "alice"})}
    assert service_settings(monkeypatch, {**config, **real}).environment == "production"


# ----------------------------------------------------------------------------- Dockerfile


def dockerfile() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, continuation lines joined and comments dropped."""
    instructions, current = [], ""
    for line in DOCKERFILE.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.endswith("\\"):
            current += line[:-1] + " "
            continue
        keyword, _, rest = (current + line).partition(" ")
        instructions.append((keyword.upper(), rest.strip()))
        current = ""
    return instructions


def shell_commands(line: str) -> list[list[str]]:
    """The words of each command in a shell line, split at ``&&``, ``||`` and ``;`` outside
    quotes."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    commands: list[list[str]] = [[]]
    for token in lexer:
        if token in ("&&", "||", ";"):
            commands.append([])
        else:
            commands[-1].append(token)
    return [c for c in commands if c]


def test_dockerfile_builds_on_the_official_python_image_by_default():
    instructions = dockerfile()
    assert instructions[0] == ("ARG", "BASE_IMAGE=python:3.11-slim")
    assert [rest for keyword, rest in instructions if keyword == "FROM"] == ["${BASE_IMAGE}"]


def test_build_context_leaves_out_the_checkout_state():
    # at the root, where every builder reads it (the classic one and docker-compose 1.x too)
    patterns = (ROOT / ".dockerignore").read_text().split()
    assert {".git", ".venv", "**/__pycache__", "runs"} <= set(patterns)
    assert not (DOCKERFILE.parent / "Dockerfile.dockerignore").exists()


def pip_installs(instructions: list[tuple[str, str]]) -> list[tuple[int, list[str]]]:
    """(index of the RUN instruction, pip's arguments after `install`) for every pip install."""
    return [
        (i, words[words.index("install") + 1 :])
        for i, (keyword, rest) in enumerate(instructions)
        if keyword == "RUN"
        for words in shell_commands(rest)
        if words[:2] == ["pip", "install"] or words[:4] == ["python", "-m", "pip", "install"]
    ]


def test_dockerfile_installs_the_lock_then_the_project():
    """Finding 3 of issue 27: the dependencies are a layer of their own, from the lock alone
    and before any code is copied (a code change reuses it); numba's kernels are compiled
    from core/ before api/ and worker/ are copied (a change there reuses them too); the
    project is installed last, without its dependencies (all pinned by the lock) and without
    a download of its build backend."""
    instructions = dockerfile()
    installs = pip_installs(instructions)
    assert len(installs) == 2, installs
    (lock_at, lock_args), (project_at, project_args) = installs
    assert lock_args == ["--no-deps", "-r", "/tmp/requirements.lock"]
    assert project_args == ["--no-deps", "--no-build-isolation", "-e", "."]
    copies = {
        rest.split()[0]: i for i, (keyword, rest) in enumerate(instructions) if keyword == "COPY"
    }
    assert [c for c, i in copies.items() if i < lock_at] == ["deploy/requirements.lock"]
    assert {c for c, i in copies.items() if lock_at < i < project_at} == {
        "core", "pyproject.toml", "api", "worker"
    }  # fmt: skip
    (warm_up,) = [i for i, (k, rest) in enumerate(instructions) if "warm_up()" in rest]
    assert copies["core"] < warm_up < min(copies["api"], copies["worker"], copies["pyproject.toml"])


def locked() -> dict[str, str]:
    """The lock's pins, canonical name -> version."""
    from packaging.utils import canonicalize_name

    pins = {}
    for line in LOCK.read_text().splitlines():
        if line and not line.startswith((" ", "#")):
            name, _, version = line.partition("==")
            assert version, f"not a pin: {line!r}"
            pins[canonicalize_name(name)] = version.strip()
    return pins


def test_lock_pins_what_pyproject_and_the_image_ask_for():
    """Every dependency of the project, its cad extra and deploy/requirements.in (Flower, the
    build backend) is pinned in deploy/requirements.lock at a version its specifier allows:
    a stale lock (pyproject changed, `./dev lock` not run) fails here."""
    import tomllib

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    project = tomllib.loads(PYPROJECT.read_text())["project"]
    wanted = [*project["dependencies"], *project["optional-dependencies"]["cad"]]
    wanted += [
        line for line in LOCK_INPUT.read_text().splitlines() if line and not line.startswith("#")
    ]
    pins = locked()
    for spec in wanted:
        req = Requirement(spec)
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is not in the lock: run ./dev lock"
        assert req.specifier.contains(pins[name], prereleases=True), (spec, pins[name])
    for extra in Requirement(next(d for d in wanted if d.startswith("celery"))).extras:
        assert extra == "redis" and "redis" in pins
    build = tomllib.loads(PYPROJECT.read_text())["build-system"]["requires"]
    for spec in build:
        req = Requirement(spec)
        assert req.specifier.contains(pins[canonicalize_name(req.name)]), spec
    assert not re.search(r"index-url|find-links|://", LOCK.read_text()), "no index in the lock"


def test_dockerfile_runs_unprivileged_and_serves_the_api():
    instructions = dockerfile()
    users = [rest for keyword, rest in instructions if keyword == "USER"]
    assert users, "no USER line: the image would run as root"
    assert users[-1].split(":")[0] not in ("root", "0")
    (cmd,) = [rest for keyword, rest in instructions if keyword == "CMD"]
    assert json.loads(cmd) == API_COMMAND


# ----------------------------------------------------------------------------- docs


def test_deploy_doc_covers_the_settings_and_commands(services, manifests):
    text = DEPLOY_DOC.read_text()
    names = set(environment(services["api"]))
    names |= set(find(manifests, "ConfigMap", "crdesign-config")["data"])
    for name in sorted(names):
        assert f"`{name}`" in text, f"{name} is not documented in docs/DEPLOY.md"
    # every variable the compose files read, the stand-in's aside (their own section)
    files = [COMPOSE, *ROOT.joinpath("deploy").glob("docker-compose.*.yml")]
    read = {v for f in files for v in re.findall(r"\$\{(\w+)", f.read_text())}
    for name in sorted(read - {"CRDESIGN_BASE_IMAGE", "CRDESIGN_REDIS_IMAGE"}):
        assert f"`{name}`" in text, f"{name} is not documented in docs/DEPLOY.md"
    commands = [shlex.join(c) for c in (API_COMMAND, WORKER_COMMAND, FLOWER_COMMAND)]
    runbooks = [f"deploy/runbooks/{p.name}" for p in ROOT.glob("deploy/runbooks/*.sh")]
    for snippet in ["--scale worker=", "kubectl apply -f deploy/k8s/", *commands, *runbooks]:
        assert snippet in text, snippet
    # both Compose 1.29 and 2: the commands go through one variable naming either
    assert 'compose="docker compose"' in text and "compose=docker-compose" in text
