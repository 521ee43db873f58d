#!/usr/bin/env bash
# Restore Redis from a backup.sh file: stops the stack's running containers (nothing may
# write to Redis, and Redis itself must not save over the restored files), replaces the
# contents of the Redis volume with the backup's, and starts again what it stopped. On a
# stack that was removed (`down -v`), Redis's container and volume are created first and only
# Redis is started: then `up -d --scale worker=N`. docs/DEPLOY.md, "Backup and restore".
#   deploy/runbooks/restore.sh FILE.tar [COMPOSE ARGS: -p NAME -f FILE ...]
set -euo pipefail
in=${1:?usage: restore.sh FILE.tar [compose arguments]}
shift
compose_args=("$@")
# shellcheck source=deploy/runbooks/compose.sh
. "$(dirname "$0")/compose.sh"
[ -r "$in" ] || { say "cannot read $in"; exit 1; }

# everything that writes first (workers with their grace period: a warm shutdown), then Redis
was_running=$(for s in api worker flower redis; do running "$s"; done)
writers=$(for s in api worker flower; do running "$s"; done)
[ -n "$writers" ] && docker stop $writers >/dev/null
c=$(dc ps -a -q redis)  # -a: Compose 2 lists running containers only without it
[ -n "$c" ] && docker stop "$c" >/dev/null
if [ -z "$c" ]; then
    dc up --no-start --no-deps redis >/dev/null 2>&1
    c=$(dc ps -a -q redis)
    was_running=$c
fi
volume=$(docker inspect -f '{{range .Mounts}}{{if eq .Destination "/data"}}{{.Name}}{{end}}{{end}}' "$c")
image=$(docker inspect -f '{{.Config.Image}}' "$c")
[ -n "$volume" ] || { say "Redis's /data is not a volume"; exit 1; }
# docker cp's tar holds the directory "data/": its contents replace the volume's
docker run --rm -i --network none --entrypoint sh -v "$volume:/data" "$image" -c \
    'find /data -mindepth 1 -delete && tar -x -p --numeric-owner -C /data --strip-components=1' <"$in"
say "restored $in into volume $volume"
# Redis first, then (once it answers PONG, as its healthcheck) the rest
docker start "$c" >/dev/null
for _ in $(seq 300); do
    docker exec "$c" redis-cli ping 2>/dev/null | grep -qx PONG && break
    sleep 0.2
done
others=$(grep -vxF "$c" <<<"$was_running" || true)
[ -n "$others" ] && docker start $others >/dev/null
say "started again: Redis and $(wc -w <<<"$others") other containers"
