# Sourced by the runbook scripts beside it: `dc ARGS` runs compose on the operator's stack.
# COMPOSE: the compose command (default `docker compose` where that answers, else Debian's
# `docker-compose` 1.29); the script's compose arguments (-p NAME, -f FILE ...) come before
# each command, as do COMPOSE_PROJECT_NAME and COMPOSE_FILE from the environment.
if [ -z "${COMPOSE:-}" ]; then
    if docker compose version >/dev/null 2>&1; then COMPOSE="docker compose"; else COMPOSE=docker-compose; fi
fi
read -r -a compose_cmd <<<"$COMPOSE"
dc() { "${compose_cmd[@]}" "${compose_args[@]}" "$@"; }

# running SERVICE: ids of the service's running containers, one a line
running() {
    dc ps -q "$1" | xargs -r docker inspect -f '{{if .State.Running}}{{.Id}}{{end}}' | sed '/^$/d'
}

say() { printf '%s %s\n' "$(date -u +%H:%M:%S)" "$*" >&2; }
