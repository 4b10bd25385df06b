#!/usr/bin/env bash
# Build the base image rrmpc-base:bookworm without pulling anything:
# debootstrap a minimal Debian bookworm root filesystem from Debian's package
# archive, pack it as a tarball and `docker import` it.
#
#   FORCE=1            rebuild the image and the cached rootfs tarball
#   BASE_IMAGE=...     image name (default rrmpc-base:bookworm)
#   DEBIAN_MIRROR=...  archive to debootstrap from (default: debootstrap's own)
#
# Idempotent: does nothing when the image already exists (unless FORCE=1);
# re-imports the cached tarball docker/context/rootfs-bookworm.tar.gz when the
# image is gone but the tarball is there. Needs root (debootstrap) and docker.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
ctx="$here/context"
suite=bookworm
image="${BASE_IMAGE:-rrmpc-base:$suite}"
tarball="$ctx/rootfs-$suite.tar.gz"
force="${FORCE:-0}"
# python3 + venv for the project, ca-certificates for TLS, iproute2 for tc
# (tbf/netem jamming experiments), procps for ps/kill inside containers.
packages="python3,python3-venv,ca-certificates,iproute2,procps"

log() { printf '[build-base] %s\n' "$*" >&2; }

if [[ "$force" != 1 ]] && docker image inspect "$image" >/dev/null 2>&1; then
    log "$image exists; skipping (FORCE=1 rebuilds)"
    exit 0
fi

mkdir -p "$ctx"
start=$(date +%s)

if [[ "$force" == 1 || ! -s "$tarball" ]]; then
    if [[ "$(id -u)" != 0 ]]; then
        log "debootstrap needs root"; exit 1
    fi
    if ! command -v debootstrap >/dev/null 2>&1; then
        log "debootstrap is not installed: installing it from Debian's packages (apt-get)"
        if ! apt_log="$( { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap; } 2>&1)"; then
            printf '%s\n' "$apt_log" | tail -n 5 >&2; log "error: could not install debootstrap"; exit 1
        fi
    fi
    rootfs="$(mktemp -d "$ctx/rootfs.XXXXXX")"
    trap 'rm -rf "$rootfs"' EXIT
    log "debootstrap --variant=minbase $suite into $rootfs (a few minutes)"
    # shellcheck disable=SC2086
    debootstrap --variant=minbase --include="$packages" "$suite" "$rootfs" ${DEBIAN_MIRROR:-} \
        >"$ctx/debootstrap.log" 2>&1 || { tail -n 30 "$ctx/debootstrap.log" >&2; exit 1; }
    # Slim it: package caches and lists, docs, man pages, non-C locales.
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
           "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/info/* \
           "$rootfs"/var/log/* "$rootfs"/tmp/* "$rootfs"/root/.cache
    find "$rootfs"/usr/share/locale -mindepth 1 -maxdepth 1 ! -name 'C.*' -exec rm -rf {} +
    # Inside a container the host supplies these.
    : >"$rootfs/etc/hostname"
    rm -f "$rootfs/etc/resolv.conf"
    log "packing $tarball"
    tar --numeric-owner --xattrs -C "$rootfs" -czf "$tarball.tmp" .
    mv "$tarball.tmp" "$tarball"
    rm -rf "$rootfs"; trap - EXIT
else
    log "reusing cached $tarball"
fi

log "docker import -> $image"
docker import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8' \
    --change 'CMD ["/bin/bash"]' \
    --message "debootstrap --variant=minbase $suite ($packages)" \
    "$tarball" "$image" >/dev/null
log "done in $(( $(date +%s) - start )) s: $(docker image inspect -f '{{.Size}}' "$image" | awk '{printf "%.0f MB", $1/1e6}')"
