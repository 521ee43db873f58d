"""The deployment files (compose, Dockerfile, k8s manifests) agree with the service's processes."""

from __future__ import annotations

import copy
import json
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path
from urllib.parse import urlsplit

import pytest
import redis
import yaml
from compose_harness import compose_command
from support import free_port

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

POD_KINDS = ("Deployment", "StatefulSet", "DaemonSet", "Job")
PROJECT_VERSION = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
# the Kubernetes releases the manifests are checked against (kubernetes-validate's schemas,
# shipped in the package: no network), from the oldest still common in managed clusters
K8S_VERSIONS = tuple(f"1.{minor}" for minor in range(28, 38))


@pytest.fixture(scope="module")
def manifests() -> list[tuple[Path, dict]]:
    files = sorted(K8S.rglob("*.yaml")) + sorted(K8S.rglob("*.yml"))
    assert files, "no manifests in deploy/k8s/"
    return [(f, doc) for f in files for doc in yaml.safe_load_all(f.read_text()) if doc]


def find(manifests, kind: str, name: str) -> dict:
    found = [d for _, d in manifests if d["kind"] == kind and d["metadata"]["name"] == name]
    assert len(found) == 1, f"expected one {kind} {name}, found {len(found)}"
    return found[0]


def of_kind(manifests, kind: str) -> list[dict]:
    return [d for _, d in manifests if d["kind"] == kind]


def container(deployment: dict) -> dict:
    (c,) = deployment["spec"]["template"]["spec"]["containers"]
    return c


def pod_templates(manifests) -> dict[str, dict]:
    """name -> pod template ({metadata, spec}) of every workload."""
    return {d["metadata"]["name"]: d["spec"]["template"] for d in
            (d for _, d in manifests if d["kind"] in POD_KINDS)}  # fmt: skip


def all_containers(pod: dict) -> list[dict]:
    return [*pod.get("initContainers", []), *pod["containers"], *pod.get("ephemeralContainers", [])]


def k8s_command(c: dict) -> list[str]:
    return argv(c.get("command", [])) + argv(c.get("args", []))


def expand(value: str, env: dict[str, str]) -> str:
    """Kubernetes' $(VAR) expansion of an env value or a command word."""
    return re.sub(r"\$\((\w+)\)", lambda m: env.get(m.group(1), m.group(0)), value)


def container_env(c: dict, secrets: dict[str, dict[str, str]]) -> dict[str, str]:
    """The environment a container gets (its ConfigMaps' and env's values, secrets from
    `secrets`: name -> key -> value), $(VAR) references expanded in order as Kubernetes does."""
    env: dict[str, str] = {}
    for e in c.get("env", []):
        ref = e.get("valueFrom", {}).get("secretKeyRef")
        env[e["name"]] = secrets[ref["name"]][ref["key"]] if ref else expand(e["value"], env)
    return env


def quantity(q: str | int | float) -> float:
    """A Kubernetes quantity ("1536Mi", "1500m", "2") as a number (bytes or cores)."""
    units = {"m": 1e-3, "k": 1e3, "M": 1e6, "G": 1e9, "Ki": 2**10, "Mi": 2**20, "Gi": 2**30}
    match = re.fullmatch(r"(\d+(?:\.\d+)?)([a-zA-Z]*)", str(q))
    assert match, f"not a quantity: {q!r}"
    number, unit = match.groups()
    return float(number) * (units[unit] if unit else 1.0)


def redis_bytes(size: str) -> int:
    """A redis-server memory size ("1gb", "512mb", "100000") in bytes."""
    match = re.fullmatch(r"(\d+)([a-z]*)", size.lower())
    assert match, f"not a redis-server size: {size!r}"
    number, unit = match.groups()
    units = {"": 1, "k": 1000, "kb": 1024, "m": 10**6, "mb": 2**20, "g": 10**9, "gb": 2**30}
    return int(number) * units[unit]


def test_k8s_documents_are_named_and_namespace_less(manifests):
    for path, doc in manifests:
        where = f"{path.relative_to(ROOT)}: {doc.get('kind')}"
        assert doc.get("apiVersion") and doc.get("kind"), where
        assert doc.get("metadata", {}).get("name"), where
        assert "namespace" not in doc["metadata"], where
        assert doc["metadata"].get("labels", {}).get("app.kubernetes.io/part-of") == "crdesign"


@pytest.mark.parametrize("version", K8S_VERSIONS)
def test_k8s_manifests_pass_the_schema_validator(manifests, version):
    """Every document against the API schemas of that Kubernetes release, strict: a field
    the schema does not know (a typo, a field of a newer release) fails too."""
    from kubernetes_validate import ValidationError, validate

    for path, doc in manifests:
        try:
            validate(doc, version, strict=True)
        except ValidationError as exc:
            pytest.fail(f"{path.relative_to(ROOT)} {doc['kind']} on {version}: {exc.message}")


def test_k8s_schema_validator_catches_mistakes(manifests):
    """The validator itself refuses what it must (so the test above can fail)."""
    from kubernetes_validate import ValidationError, validate

    api = copy.deepcopy(find(manifests, "Deployment", "crdesign-api"))
    container(api)["securityContext"]["readOnlyRootFilesytem"] = True  # a typo
    with pytest.raises(ValidationError):
        validate(api, K8S_VERSIONS[-1], strict=True)
    api = copy.deepcopy(find(manifests, "Deployment", "crdesign-api"))
    container(api)["resources"]["limits"]["memory"] = ["2Gi"]
    with pytest.raises(ValidationError):
        validate(api, K8S_VERSIONS[-1], strict=True)


# the Pod Security Standards' "restricted" profile (which includes "baseline"), field by field
RESTRICTED_VOLUMES = {"configMap", "csi", "downwardAPI", "emptyDir", "ephemeral",
                      "persistentVolumeClaim", "projected", "secret"}  # fmt: skip
SAFE_SYSCTLS = {"kernel.shm_rmid_forced", "net.ipv4.ip_local_port_range",
                "net.ipv4.ip_unprivileged_port_start", "net.ipv4.tcp_syncookies",
                "net.ipv4.ping_group_range", "net.ipv4.ip_local_reserved_ports",
                "net.ipv4.tcp_keepalive_time", "net.ipv4.tcp_fin_timeout",
                "net.ipv4.tcp_keepalive_intvl", "net.ipv4.tcp_keepalive_probes"}  # fmt: skip


def restricted_violations(pod: dict) -> list[str]:
    """What in a pod spec breaks the restricted profile (empty: it passes)."""
    out = []
    psc = pod.get("securityContext", {})
    for key in ("hostNetwork", "hostPID", "hostIPC"):
        if pod.get(key):
            out.append(f"pod: {key}")
    for v in pod.get("volumes", []):
        kinds = set(v) - {"name"}
        if not kinds <= RESTRICTED_VOLUMES:
            out.append(f"volume {v['name']}: {sorted(kinds - RESTRICTED_VOLUMES)}")
    for s in psc.get("sysctls", []):
        if s["name"] not in SAFE_SYSCTLS:
            out.append(f"pod: sysctl {s['name']}")
    if psc.get("runAsUser") == 0:
        out.append("pod: runAsUser 0")
    for key in ("seLinuxOptions", "appArmorProfile"):
        if key in psc and not _confined(key, psc[key]):
            out.append(f"pod: {key}")
    for c in all_containers(pod):
        sc, where = c.get("securityContext", {}), f"container {c['name']}"
        if sc.get("privileged"):
            out.append(f"{where}: privileged")
        if sc.get("allowPrivilegeEscalation") is not False:
            out.append(f"{where}: allowPrivilegeEscalation must be false")
        if sc.get("runAsNonRoot", psc.get("runAsNonRoot")) is not True:
            out.append(f"{where}: runAsNonRoot must be true")
        if sc.get("runAsUser", psc.get("runAsUser")) in (0, None):
            out.append(f"{where}: a non-zero runAsUser (so runAsNonRoot is checked by number)")
        seccomp = sc.get("seccompProfile", psc.get("seccompProfile", {})).get("type")
        if seccomp not in ("RuntimeDefault", "Localhost"):
            out.append(f"{where}: seccompProfile {seccomp}")
        caps = sc.get("capabilities", {})
        if "ALL" not in caps.get("drop", []):
            out.append(f"{where}: capabilities must drop ALL")
        if set(caps.get("add", [])) - {"NET_BIND_SERVICE"}:
            out.append(f"{where}: adds capabilities {caps['add']}")
        if any(p.get("hostPort") for p in c.get("ports", [])):
            out.append(f"{where}: hostPort")
        if sc.get("procMount", "Default") != "Default":
            out.append(f"{where}: procMount")
        for key in ("seLinuxOptions", "appArmorProfile"):
            if key in sc and not _confined(key, sc[key]):
                out.append(f"{where}: {key}")
        if sc.get("windowsOptions", {}).get("hostProcess"):
            out.append(f"{where}: hostProcess")
    return out


def _confined(key: str, value: dict) -> bool:
    if key == "appArmorProfile":
        return value.get("type") in ("RuntimeDefault", "Localhost")
    return value.get("type") in (None, "", "container_t", "container_init_t",
                                 "container_kvm_t", "container_engine_t") and not (
        value.get("user") or value.get("role"))  # fmt: skip


def test_k8s_pods_meet_the_restricted_profile(manifests):
    pods = pod_templates(manifests)
    assert set(pods) == {"crdesign-api", "crdesign-worker", "redis"}
    for name, template in pods.items():
        assert restricted_violations(template["spec"]) == [], name


@pytest.mark.parametrize(
    "break_it",
    [
        lambda p: p["containers"][0]["securityContext"].pop("allowPrivilegeEscalation"),
        lambda p: p["initContainers"][0]["securityContext"].update(allowPrivilegeEscalation=True),
        lambda p: p["securityContext"].pop("runAsNonRoot"),
        lambda p: p["containers"][0]["securityContext"].update(runAsNonRoot=False),
        lambda p: p["securityContext"].update(runAsUser=0),
        lambda p: p["securityContext"].pop("seccompProfile"),
        lambda p: p["initContainers"][0]["securityContext"].update(
            seccompProfile={"type": "Unconfined"}),
        lambda p: p["containers"][0]["securityContext"]["capabilities"].update(drop=["NET_RAW"]),
        lambda p: p["containers"][0]["securityContext"]["capabilities"].update(add=["SYS_ADMIN"]),
        lambda p: p["containers"][0]["securityContext"].update(privileged=True),
        lambda p: p.update(hostNetwork=True),
        lambda p: p["volumes"].append({"name": "h", "hostPath": {"path": "/"}}),
        lambda p: p["containers"][0]["ports"][0].update(hostPort=8000),
    ],
)  # fmt: skip
def test_k8s_restricted_check_finds_each_breach(manifests, break_it):
    pod = copy.deepcopy(pod_templates(manifests)["crdesign-api"]["spec"])
    assert restricted_violations(pod) == []
    break_it(pod)
    assert restricted_violations(pod), "the check missed a breach of the restricted profile"


def test_k8s_root_filesystems_are_read_only_with_a_writable_tmp(manifests):
    """Every container's root is read-only; what the processes write goes to a mounted
    volume: /tmp (an emptyDir) for the API and the workers, with numba's cache and
    matplotlib's config under it, /data (the PVC) for Redis."""
    written = {"crdesign-api": ["/tmp"], "crdesign-worker": ["/tmp"], "redis": ["/data"]}
    for name, template in pod_templates(manifests).items():
        pod = template["spec"]
        volumes = {v["name"]: v for v in pod["volumes"]}
        for c in all_containers(pod):
            assert c["securityContext"]["readOnlyRootFilesystem"] is True, (name, c["name"])
        c = pod["containers"][0]
        mounts = {m["mountPath"]: volumes[m["name"]] for m in c["volumeMounts"]}
        assert sorted(mounts) == written[name]
        if name == "redis":
            continue
        assert "emptyDir" in mounts["/tmp"]
        env = {e["name"]: e.get("value") for e in c["env"]}
        for var in ("NUMBA_CACHE_DIR", "MPLCONFIGDIR"):
            assert Path(env[var]).is_relative_to("/tmp"), (name, var)


def test_k8s_init_container_carries_the_image_kernels_into_tmp(manifests):
    """The image compiles numba's kernels at build time into its NUMBA_CACHE_DIR; the init
    container copies that directory onto the emptyDir, where the main container's
    NUMBA_CACHE_DIR (the same path, /tmp mounted over it) finds it."""
    (image_cache,) = re.findall(r"NUMBA_CACHE_DIR=(\S+)", DOCKERFILE.read_text())
    for name in ("crdesign-api", "crdesign-worker"):
        pod = pod_templates(manifests)[name]["spec"]
        (init,) = pod["initContainers"]
        main = pod["containers"][0]
        assert init["image"] == main["image"]
        (mount,) = init["volumeMounts"]
        (tmp,) = [m for m in main["volumeMounts"] if m["mountPath"] == "/tmp"]
        assert mount["name"] == tmp["name"] and mount["mountPath"] != "/tmp"
        script = k8s_command(init)[-1]
        assert f"cp -R {image_cache} {mount['mountPath']}/" in script
        env = {e["name"]: e.get("value") for e in main["env"]}
        assert env["NUMBA_CACHE_DIR"] == image_cache


def test_k8s_every_container_has_requests_and_limits(manifests):
    for name, template in pod_templates(manifests).items():
        for c in all_containers(template["spec"]):
            res = c["resources"]
            for resource in ("cpu", "memory"):
                request = quantity(res["requests"][resource])
                limit = quantity(res["limits"][resource])
                assert 0 < request <= limit, (name, c["name"], resource)
        for v in template["spec"]["volumes"]:
            if "emptyDir" in v:
                assert quantity(v["emptyDir"]["sizeLimit"]) > 0, (name, v["name"])


def test_k8s_images_are_pinned(manifests):
    """No floating tag: the project's image at the project's version, Redis at a patch
    release."""
    images = {c["image"] for t in pod_templates(manifests).values()
              for c in all_containers(t["spec"])}  # fmt: skip
    assert f"crdesign:{PROJECT_VERSION}" in images
    (redis_image,) = images - {f"crdesign:{PROJECT_VERSION}"}
    # a patch release of Redis 7 (as the local stack's and compose's), not `redis:7`
    assert re.fullmatch(r"redis:7\.\d+\.\d+", redis_image), redis_image


def test_k8s_selectors_match_pod_labels(manifests):
    pods = {}
    for _, doc in manifests:
        if doc["kind"] in POD_KINDS:
            labels = doc["spec"]["template"]["metadata"]["labels"]
            assert doc["spec"]["selector"]["matchLabels"].items() <= labels.items()
            pods[doc["metadata"]["name"]] = (labels, container(doc))
    for svc in of_kind(manifests, "Service"):
        selected = [
            c for labels, c in pods.values() if svc["spec"]["selector"].items() <= labels.items()
        ]
        assert selected, f"Service {svc['metadata']['name']} selects no pods"
        ports = {p.get("name") for p in selected[0]["ports"]} | {
            p["containerPort"] for p in selected[0]["ports"]
        }
        for port in svc["spec"]["ports"]:
            assert port.get("targetPort", port["port"]) in ports, svc["metadata"]["name"]


def selects(selector: dict, labels: dict) -> bool:
    """A label selector (matchLabels, matchExpressions In/NotIn/Exists) against labels."""
    assert set(selector) <= {"matchLabels", "matchExpressions"}, selector
    if not selector.get("matchLabels", {}).items() <= labels.items():
        return False
    for e in selector.get("matchExpressions", []):
        value, op = labels.get(e["key"]), e["operator"]
        ok = {"In": value in e.get("values", []), "NotIn": value not in e.get("values", []),
              "Exists": e["key"] in labels, "DoesNotExist": e["key"] not in labels}[op]  # fmt: skip
        if not ok:
            return False
    return True


def test_k8s_disruption_budgets_and_autoscaler(manifests):
    pods = pod_templates(manifests)
    api = find(manifests, "PodDisruptionBudget", "crdesign-api")["spec"]
    worker = find(manifests, "PodDisruptionBudget", "crdesign-worker")["spec"]
    for pdb, name in ((api, "crdesign-api"), (worker, "crdesign-worker")):
        assert [n for n, t in pods.items() if selects(pdb["selector"], t["metadata"]["labels"])
                ] == [name]  # fmt: skip
    # a drain keeps one API replica serving, and takes one worker at a time
    assert (
        0 < api["minAvailable"] < find(manifests, "Deployment", "crdesign-api")["spec"]["replicas"]
    )
    assert worker["maxUnavailable"] == 1
    hpa = find(manifests, "HorizontalPodAutoscaler", "crdesign-worker")["spec"]
    target = hpa["scaleTargetRef"]
    deployment = find(manifests, target["kind"], target["name"])
    assert target["name"] == "crdesign-worker"
    # the autoscaler owns the replica count: `kubectl apply` must not reset it
    assert "replicas" not in deployment["spec"]
    assert 1 < hpa["minReplicas"] < hpa["maxReplicas"]
    cpu, queue = hpa["metrics"]
    assert (cpu["type"], cpu["resource"]["name"]) == ("Resource", "cpu")
    assert cpu["resource"]["target"]["type"] == "Utilization"
    assert 0 < cpu["resource"]["target"]["averageUtilization"] <= 100
    assert "cpu" in container(deployment)["resources"]["requests"], "utilisation needs a request"
    # the waiting work, averaged over the workers (the names: test_k8s_queue_metric_names_agree)
    assert queue["type"] == "External" and set(queue) == {"type", "external"}
    assert queue["external"]["target"]["type"] == "AverageValue"
    assert quantity(queue["external"]["target"]["averageValue"]) > 0
    assert "selector" not in queue["external"]["metric"], "the API's series has no labels"
    # scale-down waits out the metrics' dips and lets one worker go at a time
    down = hpa["behavior"]["scaleDown"]
    assert down["stabilizationWindowSeconds"] >= 300
    (policy,) = down["policies"]
    assert (policy["type"], policy["value"]) == ("Pods", 1)
    assert policy["periodSeconds"] > 0


ADAPTER = K8S / "examples" / "prometheus-adapter.yaml"


def api_scrape(manifests) -> dict[str, str]:
    """The API pods' prometheus.io annotations."""
    pod = find(manifests, "Deployment", "crdesign-api")["spec"]["template"]
    return {
        k: v for k, v in pod["metadata"]["annotations"].items() if k.startswith("prometheus.io/")
    }


def adapter_rules(manifests) -> list[dict]:
    """The external rules of the prometheus-adapter example's config."""
    config = find(manifests, "ConfigMap", "crdesign-prometheus-adapter")
    (path,) = [p for p, d in manifests if d is config]
    assert path == ADAPTER, "an example, applied in the adapter's namespace"
    rules = yaml.safe_load(config["data"]["config.yaml"])
    assert set(rules) == {"externalRules"}, "only the rule crdesign needs"
    return rules["externalRules"]


def series_of(query: str) -> str:
    """The metric name a Prometheus series selector picks: name{...} or {__name__="name"}."""
    m = re.fullmatch(r"([a-zA-Z_:][a-zA-Z0-9_:]*)(\{.*\})?", query.strip())
    if m:
        return m.group(1)
    m = re.search(r'__name__="([a-zA-Z_:][a-zA-Z0-9_:]*)"', query)
    assert m, f"the selector names no one metric: {query!r}"
    return m.group(1)


def exposed_as(rule: dict, series: str) -> str | None:
    """The name prometheus-adapter gives a series under a rule (None: the rule skips it):
    name.as with $n groups of name.matches; without `as`, $0, or $1 for one group."""
    name = rule.get("name", {})
    m = re.search(name.get("matches", ".*"), series)
    if not m:
        return None
    default = "$1" if m.re.groups == 1 else "$0"
    return re.sub(r"\$\{?(\d+)\}?", lambda g: m.group(int(g.group(1))), name.get("as") or default)


def queue_metric_problems(hpa: dict, rules: list[dict], emitted: dict[str, str]) -> list[str]:
    """Where the HPA's external metric, the adapter rule serving it and the series the API
    emits (`emitted`: name -> type) disagree (empty: they agree)."""
    wanted = [m["external"]["metric"]["name"] for m in hpa["spec"]["metrics"]
              if m["type"] == "External"]  # fmt: skip
    if len(wanted) != 1:
        return [f"the HPA has {len(wanted)} external metrics, not one"]
    (name,) = wanted
    serving = [r for r in rules if exposed_as(r, series_of(r["seriesQuery"])) == name]
    if len(serving) != 1:
        return [f"{len(serving)} adapter rules expose {name}, not one"]
    (rule,) = serving
    out = []
    series = series_of(rule["seriesQuery"])
    if series not in emitted:
        out.append(f"the API emits no {series}")
    elif emitted[series] != "gauge":
        out.append(f"{series} is a {emitted[series]}, not a gauge")
    if name != series:
        out.append(f"the HPA asks for {name}, the API emits {series}")
    if (
        "<<.Series>>" not in rule["metricsQuery"]
        or "<<.LabelMatchers>>" not in rule["metricsQuery"]
    ):
        out.append("the query does not keep to the rule's series and the HPA's namespace")
    # every API pod reports the one number in Redis: a sum counts it once per replica
    if not re.match(r"\s*max\s*(by\s*\(\s*\)\s*)?\(", rule["metricsQuery"]):
        out.append("the pods' copies of the number are not taken once (max)")
    overrides = rule.get("resources", {}).get("overrides", {})
    if {"resource": "namespace"} not in overrides.values():
        out.append("the rule does not map a label of the series to the HPA's namespace")
    return out


@pytest.fixture(scope="module")
def scraped(redis_server, manifests) -> dict[str, float | str]:
    """A real API app scraped where the API pods' annotations tell Prometheus to, with three
    evaluation messages waiting in the store: {name: type} of every metric family, and
    "pending" the value of the waiting messages."""
    from fastapi.testclient import TestClient
    from prometheus_client.parser import text_string_to_metric_families

    from api.main import create_app
    from worker.keys import P
    from worker.settings import get_settings

    r = redis.Redis.from_url(redis_server.url)
    r.flushdb()
    r.sadd(f"{P}jobs:active", "j1")
    r.rpush(f"{P}job:j1:pending", *(json.dumps([0, [i]]) for i in range(3)))
    env = {"CRDESIGN_REDIS_URL": redis_server.url,
           "CRDESIGN_API_TOKENS": json.dumps({"tok-" + "a" * 28: "alice"})}  # fmt: skip
    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)
        get_settings.cache_clear()
        try:
            with TestClient(create_app()) as client:
                response = client.get(api_scrape(manifests)["prometheus.io/path"])
        finally:
            get_settings.cache_clear()
            r.flushdb()
    assert response.status_code == 200
    families = list(text_string_to_metric_families(response.text))
    out: dict[str, float | str] = {f.name: f.type for f in families}
    (sample,) = [s for f in families if f.name == "crdesign_pending_messages" for s in f.samples]
    out["pending"] = sample.value
    return out


def test_k8s_queue_metric_names_agree(manifests, scraped):
    """The HPA's external metric is the name the adapter's rule exposes, and the series that
    rule reads is one the API's /metrics really emits: the waiting evaluation messages."""
    hpa = find(manifests, "HorizontalPodAutoscaler", "crdesign-worker")
    rules = adapter_rules(manifests)
    emitted = {k: str(v) for k, v in scraped.items() if k != "pending"}
    assert queue_metric_problems(hpa, rules, emitted) == []
    (queue,) = [m for m in hpa["spec"]["metrics"] if m["type"] == "External"]
    assert queue["external"]["metric"]["name"] == "crdesign_pending_messages"
    assert scraped["pending"] == 3.0, "the series counts the messages waiting in the store"


def test_k8s_queue_metric_check_finds_each_drift(manifests, scraped):
    """The check above fails when any one of the three names, or the query, drifts."""
    hpa = find(manifests, "HorizontalPodAutoscaler", "crdesign-worker")
    rules = adapter_rules(manifests)
    emitted = {k: str(v) for k, v in scraped.items() if k != "pending"}

    def external(h: dict) -> dict:
        (m,) = [m for m in h["spec"]["metrics"] if m["type"] == "External"]
        return m["external"]["metric"]

    renamed_hpa = copy.deepcopy(hpa)
    external(renamed_hpa)["name"] = "crdesign_queue_depth"
    assert queue_metric_problems(renamed_hpa, rules, emitted)
    for key, value in [
        ("seriesQuery", 'crdesign_pending_msgs{namespace!=""}'),
        ("name", {"matches": "^crdesign_(.*)$", "as": "crdesign_waiting_${1}"}),
        ("metricsQuery", "sum(<<.Series>>{<<.LabelMatchers>>})"),
        ("metricsQuery", "max(crdesign_pending_messages)"),
        ("resources", {"namespaced": False}),
    ]:
        broken = copy.deepcopy(rules)
        broken[0][key] = value
        assert queue_metric_problems(hpa, broken, emitted), (key, value)
    assert queue_metric_problems(hpa, rules, {**emitted, "crdesign_pending_messages": "counter"})
    gone = {k: v for k, v in emitted.items() if k != "crdesign_pending_messages"}
    assert queue_metric_problems(hpa, rules, gone)


def test_k8s_api_pods_are_scraped_at_their_port(manifests):
    """The prometheus.io annotations point at the API container's port (the path: the
    `scraped` fixture reads the metrics there)."""
    notes = api_scrape(manifests)
    assert notes["prometheus.io/scrape"] == "true"
    api = container(find(manifests, "Deployment", "crdesign-api"))
    assert int(notes["prometheus.io/port"]) in {p["containerPort"] for p in api["ports"]}


class Net:
    """Which connections the NetworkPolicies allow, for the features these use: pod
    selectors, namespaceSelector {} (any namespace), TCP/UDP ports. A peer is a pod's labels
    in this namespace, or None for anything outside it."""

    def __init__(self, policies: list[dict]):
        self.policies = [p["spec"] for p in policies]
        for spec in self.policies:
            for rule in spec.get("ingress", []) + spec.get("egress", []):
                for peer in rule.get("from", []) + rule.get("to", []):
                    assert set(peer) <= {"podSelector", "namespaceSelector"}, peer

    def _allowed(self, kind: str, subject: dict, peer: dict | None, port: int, proto: str):
        direction, key = ("Ingress", "from") if kind == "ingress" else ("Egress", "to")
        applying = [s for s in self.policies if direction in s["policyTypes"]
                    and selects(s["podSelector"], subject)]  # fmt: skip
        if not applying:
            return True  # no policy isolates this pod in that direction
        for spec in applying:
            for rule in spec.get(kind, []):
                ports = rule.get("ports")
                if ports and not any(p.get("port") == port and p.get("protocol", "TCP") == proto
                                     for p in ports):  # fmt: skip
                    continue
                peers = rule.get(key)
                if not peers or any(self._peer(p, peer) for p in peers):
                    return True
        return False

    @staticmethod
    def _peer(rule: dict, peer: dict | None) -> bool:
        if "namespaceSelector" in rule:  # {} only (asserted): any namespace, this one too
            assert rule["namespaceSelector"] == {}
            return peer is not None and selects(rule.get("podSelector", {}), peer)
        return peer is not None and selects(rule["podSelector"], peer)

    def connects(self, src: dict | None, dst: dict | None, port: int, proto: str = "TCP"):
        """src (None: outside) opening a connection to dst (None: outside the namespace)."""
        egress = src is None or self._allowed("egress", src, dst, port, proto)
        ingress = dst is None or self._allowed("ingress", dst, src, port, proto)
        return egress and ingress


def test_k8s_network_policies(manifests):
    """Default deny for every crdesign pod; Redis only from the API and the workers; the API
    on 8000 from anywhere; DNS from the API and the workers; nothing else."""
    net = Net(of_kind(manifests, "NetworkPolicy"))
    pods = {n: t["metadata"]["labels"] for n, t in pod_templates(manifests).items()}
    api, worker, redis_pod = pods["crdesign-api"], pods["crdesign-worker"], pods["redis"]
    other = {"app": "something-else"}  # another pod of the namespace
    dns = {"k8s-app": "kube-dns"}
    for policy in of_kind(manifests, "NetworkPolicy"):
        assert any(selects(policy["spec"]["podSelector"], p) for p in pods.values())
    assert net.connects(api, redis_pod, 6379) and net.connects(worker, redis_pod, 6379)
    assert not net.connects(None, redis_pod, 6379) and not net.connects(other, redis_pod, 6379)
    assert not net.connects(redis_pod, redis_pod, 6379)
    assert not net.connects(api, redis_pod, 6380)
    assert net.connects(None, api, 8000) and net.connects(other, api, 8000)
    assert not net.connects(None, api, 8001)
    assert not net.connects(None, worker, 8000) and not net.connects(api, worker, 8000)
    assert not net.connects(worker, api, 8000), "workers have no business with the API"
    for src in (api, worker):
        assert net.connects(src, dns, 53, "UDP") and net.connects(src, dns, 53, "TCP")
        assert not net.connects(src, None, 443), "no egress to the outside"
    assert not net.connects(redis_pod, dns, 53, "UDP") and not net.connects(redis_pod, None, 443)
    # pods that are not crdesign's keep their own rules
    assert net.connects(other, None, 443) and net.connects(None, other, 80)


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
    # readiness: Redis answers within its deadline (no worker needed); liveness: it serves
    assert c["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert c["livenessProbe"]["httpGet"]["path"] == "/healthz"
    # /readyz waits up to CRDESIGN_REDIS_TIMEOUT for Redis: the probe waits longer
    redis_timeout = Settings.model_fields["redis_timeout"].default
    assert c["readinessProbe"]["timeoutSeconds"] > redis_timeout
    assert 8000 in {p["containerPort"] for p in c["ports"]}
    (tokens,) = [e for e in c.get("env", []) if e["name"] == "CRDESIGN_API_TOKENS"]
    assert tokens["valueFrom"]["secretKeyRef"]["name"] == "crdesign-tokens"
    find(manifests, "Service", "crdesign-api")


def test_k8s_worker(manifests):
    worker = find(manifests, "Deployment", "crdesign-worker")
    pod = worker["spec"]["template"]["spec"]
    config = find(manifests, "ConfigMap", "crdesign-config")["data"]
    limit = float(config.get("CRDESIGN_EVAL_TIME_LIMIT", EVAL_TIME_LIMIT))
    assert pod["terminationGracePeriodSeconds"] > max(limit, EVAL_TIME_LIMIT)
    c = container(worker)
    resources = c["resources"]
    assert str(resources["requests"]["cpu"]) == "1"
    assert resources["requests"]["memory"] == "1Gi"
    assert resources["limits"]["memory"] == "1536Mi"
    # liveness: this worker's heartbeat; the startup probe covers loading the kernels
    for probe in ("startupProbe", "livenessProbe"):
        assert c[probe]["exec"]["command"] == ["python", "-m", "worker.alive"], probe
        assert c[probe]["timeoutSeconds"] > TIMEOUT_ALIVE
    heartbeat_ttl = Settings.model_fields["heartbeat_ttl"].default
    assert c["livenessProbe"]["periodSeconds"] > heartbeat_ttl
    startup = c["startupProbe"]["periodSeconds"] * c["startupProbe"]["failureThreshold"]
    assert startup >= 300, "a cold start compiling the kernels on a busy node takes minutes"


def redis_container_args(manifests) -> tuple[dict, list[str]]:
    c = container(find(manifests, "Deployment", "redis"))
    return c, k8s_command(c)


def test_k8s_redis(manifests):
    redis_deployment = find(manifests, "Deployment", "redis")
    c, args = redis_container_args(manifests)
    assert args[0] == "redis-server"
    assert option(args, "--appendonly") == "yes"
    assert option(args, "--maxmemory-policy") == "noeviction"
    # full Redis answers "OOM command not allowed" well before the kernel kills it at its
    # limit: half the limit stays for fragmentation, buffers and the AOF rewrite's fork
    maxmemory = redis_bytes(option(args, "--maxmemory") or "0")
    limit = quantity(c["resources"]["limits"]["memory"])
    assert 0 < maxmemory <= limit / 2
    assert quantity(c["resources"]["requests"]["memory"]) >= maxmemory
    (mount,) = [m for m in c["volumeMounts"] if m["mountPath"] == "/data"]
    pod = redis_deployment["spec"]["template"]["spec"]
    (volume,) = [v for v in pod["volumes"] if v["name"] == mount["name"]]
    find(manifests, "PersistentVolumeClaim", volume["persistentVolumeClaim"]["claimName"])
    assert pod["securityContext"]["fsGroup"] == pod["securityContext"]["runAsUser"]
    assert redis_deployment["spec"]["replicas"] == 1
    assert redis_deployment["spec"]["strategy"]["type"] == "Recreate", (
        "never two writers on one AOF"
    )


def test_k8s_redis_password_from_the_secret(manifests):
    """Redis's requirepass, its probes' REDISCLI_AUTH and the password in the API's and the
    workers' Redis URL all come from one Secret key; the URL names the Redis Service."""
    secrets = {
        "crdesign-tokens": {"CRDESIGN_API_TOKENS": "{}"},
        "crdesign-redis": {"password": "s3cret"},
    }
    c, args = redis_container_args(manifests)
    env = container_env(c, secrets)
    assert expand(option(args, "--requirepass") or "", env) == "s3cret"
    assert env["REDISCLI_AUTH"] == "s3cret"
    for name in ("crdesign-api", "crdesign-worker"):
        url = urlsplit(container_env(container(find(manifests, "Deployment", name)), secrets)
                       ["CRDESIGN_REDIS_URL"])  # fmt: skip
        assert (url.scheme, url.password, url.port) == ("redis", "s3cret", 6379), name
        service = find(manifests, "Service", url.hostname)
        assert url.port in {p["port"] for p in service["spec"]["ports"]}
    assert "CRDESIGN_REDIS_URL" not in find(manifests, "ConfigMap", "crdesign-config")["data"]


@pytest.fixture
def redis_with_password(tmp_path, manifests):
    """redis-server with the manifest's arguments, its password set, on a free loopback
    port; yields (port, password)."""
    if shutil.which("redis-server") is None:
        pytest.skip("no redis-server")
    password = "p" * 24
    _, args = redis_container_args(manifests)
    args = [expand(a, {"REDIS_PASSWORD": password}) for a in args]
    port = free_port()
    proc = subprocess.Popen([shutil.which("redis-server"), *args[1:], "--port", str(port),
                             "--bind", "127.0.0.1", "--dir", str(tmp_path), "--save", ""],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        client = redis.Redis(port=port, password=password)
        deadline = time.monotonic() + 10
        while True:
            try:
                client.ping()
                break
            except redis.ConnectionError:
                assert time.monotonic() < deadline, "redis-server did not start"
                time.sleep(0.05)
        yield port, password
    finally:
        proc.terminate()
        proc.wait(30)


def test_k8s_redis_runs_with_the_manifest_arguments(redis_with_password):
    port, password = redis_with_password
    client = redis.Redis(port=port, password=password)
    config = client.config_get("maxmemory*")
    assert config["maxmemory"] == str(2**30) and config["maxmemory-policy"] == "noeviction"
    assert client.config_get("appendonly")["appendonly"] == "yes"
    with pytest.raises(redis.AuthenticationError):
        redis.Redis(port=port).ping()


def run_probe(probe: dict, port: int, env: dict[str, str]) -> int:
    """An exec probe's exit code, run here against redis-server on `port`."""
    command = probe["exec"]["command"]
    assert command[:2] == ["sh", "-c"]
    script = command[2].replace("redis-cli", f"redis-cli -p {port}")
    done = subprocess.run(["sh", "-c", script], env={"PATH": os.environ["PATH"], **env},
                          capture_output=True, timeout=30)  # fmt: skip
    return done.returncode


def test_k8s_redis_probes_fail_on_noauth(manifests, redis_with_password):
    """With the right password the probes pass; with a wrong or no password (NOAUTH) they
    fail, where a bare `redis-cli ping` exits 0 on the error reply."""
    port, password = redis_with_password
    c, _ = redis_container_args(manifests)
    for name in ("readinessProbe", "livenessProbe"):
        probe = c[name]
        assert run_probe(probe, port, {"REDISCLI_AUTH": password}) == 0, name
        assert run_probe(probe, port, {"REDISCLI_AUTH": "wrong"}) != 0, name
        assert run_probe(probe, port, {}) != 0, name
    bare = subprocess.run(["redis-cli", "-p", str(port), "ping"], capture_output=True, text=True,
                          env={"PATH": os.environ["PATH"]}, timeout=30)  # fmt: skip
    assert "NOAUTH" in bare.stdout + bare.stderr and bare.returncode == 0


@pytest.fixture
def loading_redis():
    """A stand-in for Redis loading its AOF after a restart: AUTH answers +OK (Redis allows
    it while loading), every other command -LOADING, as redis-server does. Yields its port."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    server.settimeout(0.2)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            with conn:
                while data := conn.recv(4096):
                    loading = b"-LOADING Redis is loading the dataset in memory\r\n"
                    conn.sendall(b"+OK\r\n" if b"AUTH" in data.upper() else loading)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield server.getsockname()[1]
    stop.set()
    thread.join(5)
    server.close()


def test_k8s_redis_loading_is_alive_but_not_ready(manifests, loading_redis):
    c, _ = redis_container_args(manifests)
    env = {"REDISCLI_AUTH": "pw"}
    assert run_probe(c["livenessProbe"], loading_redis, env) == 0, "killing it restarts the load"
    assert run_probe(c["readinessProbe"], loading_redis, env) != 0, "it cannot serve yet"
    assert run_probe(c["livenessProbe"], free_port(), env) != 0, "nothing listening"


TIMEOUT_ALIVE = 2.0  # s: worker.alive's own timeout for Redis


def alive(url: str, *args: str) -> subprocess.CompletedProcess[str]:
    """`python -m worker.alive` as the worker's probe runs it, in a process of its own."""
    env = {**os.environ, "CRDESIGN_REDIS_URL": url, "CRDESIGN_ENVIRONMENT": "development"}
    return subprocess.run([sys.executable, "-m", "worker.alive", *args], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=60)  # fmt: skip


def test_worker_alive_follows_the_heartbeat(redis_with_password, manifests):
    """The liveness probe against a real redis-server with a password: no heartbeat -> 1, a
    heartbeat as the worker writes it -> 0, expired -> 1; a wrong or no password -> 1; Redis
    gone or hung -> 0 (a restart would not help), within the probe's timeout."""
    from celery.utils.nodenames import default_nodename

    from worker import alive as alive_module
    from worker.store import JobStore

    assert alive_module.TIMEOUT == TIMEOUT_ALIVE
    assert alive_module.DEFAULT_URL == Settings.model_fields["redis_url"].default
    port, password = redis_with_password
    url = f"redis://:{password}@127.0.0.1:{port}/0"
    check = alive_module.check
    # the command itself, in a process of its own as the probe runs it
    assert alive(url, "--name", "w1@pod").returncode == 1
    store = JobStore.from_url(url)
    store.heartbeat("w1@pod", ttl=60.0, instance="abc", concurrency=1)
    done = alive(url, "--name", "w1@pod")
    assert done.returncode == 0, done.stderr
    assert check(url, "w2@pod")[0] == 1, "another worker's beat counts not"
    store.heartbeat("w1@pod", ttl=0.2, instance="abc", concurrency=1)
    assert check(url, "w1@pod")[0] == 0
    time.sleep(0.4)
    assert check(url, "w1@pod")[0] == 1, "an expired heartbeat"
    # the default name is Celery's for this host, as `crdesign worker` runs without --name
    assert alive_module.default_name() == default_nodename(None)
    store.heartbeat(default_nodename(None), ttl=60.0)
    assert alive(url).returncode == 0
    # the URL's database is the one read
    assert check(f"redis://:{password}@127.0.0.1:{port}/1", "w1@pod")[0] == 1
    assert check(f"redis://:wrong@127.0.0.1:{port}/0", "w1@pod")[0] == 1
    assert check(f"redis://127.0.0.1:{port}/0", "w1@pod")[0] == 1, "NOAUTH"
    code, message = check(f"redis://:{password}@127.0.0.1:{free_port()}/0", "w1@pod")
    assert code == 0 and "unreachable" in message
    timeout = container(find(manifests, "Deployment", "crdesign-worker"))["livenessProbe"][
        "timeoutSeconds"
    ]
    with socket.socket() as hung:  # accepts connections, never answers: a paused Redis
        hung.bind(("127.0.0.1", 0))
        hung.listen(8)
        start = time.monotonic()
        done = alive(f"redis://:{password}@127.0.0.1:{hung.getsockname()[1]}/0")
        took = time.monotonic() - start
    assert done.returncode == 0 and "unreachable" in done.stdout
    assert TIMEOUT_ALIVE <= took < timeout, "one try, within the probe's timeout"


def test_k8s_config_and_secret_references_resolve(manifests):
    for template in pod_templates(manifests).values():
        for c in all_containers(template["spec"]):
            for source in c.get("envFrom", []):
                find(manifests, "ConfigMap", source["configMapRef"]["name"])
            for e in c.get("env", []):
                ref = e.get("valueFrom", {}).get("secretKeyRef")
                if ref:
                    secret = find(manifests, "Secret", ref["name"])
                    assert ref["key"] in {**secret.get("data", {}), **secret.get("stringData", {})}


def test_k8s_secret_example_is_a_placeholder_applied_apart(manifests):
    paths = {p for p, d in manifests if d["kind"] == "Secret"}
    assert paths == {K8S / "examples" / "secret.yaml"}, (
        "kubectl apply -f deploy/k8s/ must not overwrite real tokens or passwords"
    )
    assert "replace" in (K8S / "examples" / "secret.yaml").read_text().lower()
    tokens = json.loads(
        find(manifests, "Secret", "crdesign-tokens")["stringData"]["CRDESIGN_API_TOKENS"]
    )
    # production (the ConfigMap's setting) refuses these, so the example cannot go live unedited
    assert tokens and all(t.startswith("change-me") for t in tokens)
    config = find(manifests, "ConfigMap", "crdesign-config")["data"]
    assert config["CRDESIGN_ENVIRONMENT"] == "production"
    password = find(manifests, "Secret", "crdesign-redis")["stringData"]["password"]
    assert password.startswith("change-me")  # refused in production too (worker/settings.py)
    assert re.fullmatch(r"[A-Za-z0-9_-]+", password), "written into the Redis URL as it is"


def test_k8s_ingress_example_serves_the_api_over_tls(manifests):
    ingress = find(manifests, "Ingress", "crdesign-api")
    (path,) = [p for p, d in manifests if d is ingress]
    assert path.parent == K8S / "examples", "an example, not applied with deploy/k8s/"
    spec = ingress["spec"]
    (tls,) = spec["tls"]
    (rule,) = spec["rules"]
    assert rule["host"] in tls["hosts"] and tls["secretName"]
    (backend_path,) = rule["http"]["paths"]
    backend = backend_path["backend"]["service"]
    service = find(manifests, "Service", backend["name"])
    assert backend["port"]["name"] in {p["name"] for p in service["spec"]["ports"]}
    # an upload of the largest allowed size passes the proxy
    notes = ingress["metadata"]["annotations"]
    body = quantity(notes["nginx.ingress.kubernetes.io/proxy-body-size"].replace("m", "Mi"))
    assert body > Settings.model_fields["max_upload_bytes"].default
    assert notes["nginx.ingress.kubernetes.io/proxy-buffering"] == "off", "event streams"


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
    # the worker autoscaler's queue metric: what to install for it, by the HPA's name for it
    hpa = find(manifests, "HorizontalPodAutoscaler", "crdesign-worker")["spec"]
    (queue,) = [m["external"]["metric"]["name"] for m in hpa["metrics"] if m["type"] == "External"]
    for snippet in [f"`{queue}`", "examples/prometheus-adapter.yaml", "FailedGetExternalMetric"]:
        assert snippet in text, snippet
    # both Compose 1.29 and 2: the commands go through one variable naming either
    assert 'compose="docker compose"' in text and "compose=docker-compose" in text
