#!/usr/bin/env bash
# Upgrade the workers one at a time: for each running worker container, start one more from
# the service's current image (build or pull it first), wait until its Celery worker is
# ready, then stop the old one with its grace period (SIGTERM: a warm shutdown, its running
# evaluation finishes) and remove it. The API, Flower and Redis are not touched, and as many
# workers as before stay up throughout (one more during each step). docs/DEPLOY.md, "Upgrade".
#   deploy/runbooks/roll-workers.sh [COMPOSE ARGS: -p NAME -f FILE ...]
set -euo pipefail
compose_args=("$@")
# shellcheck source=deploy/runbooks/compose.sh
. "$(dirname "$0")/compose.sh"

old=$(running worker)
n=$(wc -w <<<"$old")
[ "$n" -gt 0 ] || { say "no running worker container"; exit 1; }
for c in $old; do
    before=$(running worker | sort)
    dc up -d --no-deps --no-recreate --scale "worker=$((n + 1))" worker >/dev/null 2>&1
    new=$(comm -13 <(printf '%s\n' "$before") <(running worker | sort))
    [ "$(wc -w <<<"$new")" -eq 1 ] || { say "expected one new worker container, got: $new"; exit 1; }
    # Celery logs "celery@HOST ready." once it consumes (as text or inside a JSON line:
    # CRDESIGN_LOG_FORMAT); a new CPU may compile kernels first. grep reads all of the log
    # (no -q), so that docker logs never dies of SIGPIPE, which pipefail would count as a miss
    for _ in $(seq 600); do
        docker logs "$new" 2>&1 | grep -E 'celery@[^ "]+ ready\.' >/dev/null && break
        sleep 0.5
    done
    docker logs "$new" 2>&1 | grep -E 'celery@[^ "]+ ready\.' >/dev/null || { say "worker ${new:0:12} not ready in 300 s"; exit 1; }
    say "worker ${new:0:12} ready; stopping ${c:0:12}"
    docker stop -t "$(docker inspect -f '{{.Config.StopTimeout}}' "$c")" "$c" >/dev/null
    docker rm "$c" >/dev/null
done
say "rolled $n worker containers"
