#!/usr/bin/env bash
# Back up Redis (every job, result, upload and queued task) to a tar file while the stack
# runs: BGREWRITEAOF (the append-only file rewritten to the current data), then BGSAVE (a
# point-in-time RDB snapshot beside it), then the whole /data volume copied out of the
# container. Restore with restore.sh. docs/DEPLOY.md, "Backup and restore".
#   deploy/runbooks/backup.sh FILE.tar [COMPOSE ARGS: -p NAME -f FILE ...]
set -euo pipefail
out=${1:?usage: backup.sh FILE.tar [compose arguments]}
shift
compose_args=("$@")
# shellcheck source=deploy/runbooks/compose.sh
. "$(dirname "$0")/compose.sh"

c=$(running redis)
[ -n "$c" ] || { say "Redis is not running"; exit 1; }
cli() { docker exec "$c" redis-cli "$@"; }  # the container's REDISCLI_AUTH authenticates
info() { cli INFO persistence | tr -d '\r' | sed -n "s/^$1://p"; }
wait_for() {  # FIELD VALUE: poll INFO persistence until FIELD is VALUE (at most 10 min)
    for _ in $(seq 3000); do [ "$(info "$1")" = "$2" ] && return 0; sleep 0.2; done
    say "Redis: $1 never became $2"; return 1
}

wait_for aof_rewrite_in_progress 0
cli BGREWRITEAOF >/dev/null
wait_for aof_rewrite_scheduled 0
wait_for aof_rewrite_in_progress 0
[ "$(info aof_last_bgrewrite_status)" = ok ] || { say "BGREWRITEAOF failed"; exit 1; }
last=$(info rdb_last_save_time)
cli BGSAVE >/dev/null
for _ in $(seq 3000); do [ "$(info rdb_last_save_time)" != "$last" ] && break; sleep 0.2; done
wait_for rdb_bgsave_in_progress 0
[ "$(info rdb_last_bgsave_status)" = ok ] || { say "BGSAVE failed"; exit 1; }
docker cp "$c:/data" - >"$out"
say "backed up Redis to $out ($(du -h "$out" | cut -f1))"
