#!/usr/bin/env bash
# Local stand-ins for the official base images on a machine that cannot pull from Docker Hub.
#   deploy/standin/build-images.sh      (as root; prints "PYTHON_IMAGE REDIS_IMAGE")
#
# Each image is a Debian bookworm minbase root filesystem made by debootstrap and imported
# into the local Docker engine:
#   crdesign-standin-python:TAG  stands in for python:3.11-slim (deploy/Dockerfile's BASE_IMAGE):
#                                Python 3.11 in a venv first on PATH, useradd, and pip
#                                trusting the host's CA bundle (PyPI may sit behind a TLS proxy)
#   crdesign-standin-redis:TAG   stands in for redis:7 (docker-compose.yml's redis service)
# TAG is a digest of this script, so a changed recipe builds new images and an unchanged one
# reuses the images already in the engine (a build takes a few minutes). Older tags of the
# two names are removed when new ones are built; `docker rmi` them to remove them for good.
set -euo pipefail

recipe=$(sha256sum "${BASH_SOURCE[0]}" | cut -c1-12)
python_image=crdesign-standin-python:$recipe
redis_image=crdesign-standin-redis:$recipe
path=/opt/py/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

have() { docker image inspect "$1" >/dev/null 2>&1; }

# debootstrap leaves /proc and friends mounted in the target after some failures
unmount_under() {
    awk -v d="$1" '$2 == d || index($2, d "/") == 1 {print $2}' /proc/mounts | sort -r |
        while read -r m; do umount -l "$m"; done
}

# rootfs DIR PACKAGES: a minbase bookworm in DIR with those packages, apt's caches emptied
rootfs() {
    debootstrap --variant=minbase --cache-dir="$work/debs" --include="$2" bookworm "$1" \
        >"$1.log" 2>&1 || { tail -20 "$1.log" >&2; return 1; }
    unmount_under "$1"
    rm -rf "$1"/var/lib/apt/lists/* "$1"/var/cache/apt/*.bin
}

# import DIR NAME CHANGES...: pack DIR as image NAME with Dockerfile-style changes
import() {
    local dir=$1 name=$2
    shift 2
    local args=()
    for c in "$@"; do args+=(--change "$c"); done
    tar -C "$dir" --numeric-owner --exclude='./proc/*' --exclude='./sys/*' --exclude='./dev/*' \
        -c . | docker import "${args[@]}" - "$name" >/dev/null
}

remove_older() {
    docker image ls --format '{{.Repository}}:{{.Tag}}' "${1%%:*}" | grep -vxF "$1" |
        xargs -r docker rmi >/dev/null || true
}

# one build at a time: two concurrent runs would both build and race on the tag
exec 9>/var/lock/crdesign-standin.lock
flock 9

if ! have "$python_image" || ! have "$redis_image"; then
    work=$(mktemp -d /var/tmp/crdesign-standin.XXXXXX)
    trap 'unmount_under "$work"; rm -rf "$work"' EXIT
    mkdir "$work/debs"

    if ! have "$python_image"; then
        rootfs "$work/python" passwd,python3,python3-venv,ca-certificates
        chroot "$work/python" python3 -m venv /opt/py
        cp /etc/ssl/certs/ca-certificates.crt "$work/python/etc/ssl/certs/ca-certificates.crt"
        printf '[global]\ncert = /etc/ssl/certs/ca-certificates.crt\n' >"$work/python/etc/pip.conf"
        import "$work/python" "$python_image" "ENV PATH=$path" 'CMD ["python3"]'
        remove_older "$python_image"
    fi

    if ! have "$redis_image"; then
        rootfs "$work/redis" redis-server
        mkdir -p "$work/redis/data"
        # Debian's redis-server without a config file runs in protected mode and refuses
        # every client but loopback; the official image's entrypoint turns that off the same way.
        cat >"$work/redis/usr/local/bin/standin-entrypoint" <<'SH'
#!/bin/sh
if [ "$1" = redis-server ]; then shift; set -- redis-server "$@" --protected-mode no; fi
exec "$@"
SH
        chmod 755 "$work/redis/usr/local/bin/standin-entrypoint"
        import "$work/redis" "$redis_image" "ENV PATH=$path" 'WORKDIR /data' \
            'ENTRYPOINT ["/usr/local/bin/standin-entrypoint"]' 'CMD ["redis-server"]' \
            'EXPOSE 6379'
        remove_older "$redis_image"
    fi
fi

echo "$python_image $redis_image"
