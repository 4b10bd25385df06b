#!/usr/bin/env bash
# Build rrmpc:latest without pulling anything (`make image`):
#   1. the base image BASE_IMAGE: when it is the local rrmpc-base:* (the
#      default here, where no registry is reachable), docker/build-base.sh
#      makes it (skipped when it exists); any other base (python:3.11-slim)
#      must be there already or be pullable by the engine,
#   2. the wheelhouse docker/wheels/ (docker/wheelhouse.sh, skipped when up to
#      date),
#   3. docker build -f docker/Dockerfile with the repository as the context
#      (.dockerignore keeps it to the sources), the same build `docker compose
#      build` runs from the compose files' build: section.
#
#   IMAGE=...       image name (default rrmpc:latest)
#   BASE_IMAGE=...  the base (default rrmpc-base:bookworm)
#   REFRESH=1       passed on to wheelhouse.sh (download the wheels again)
#   FORCE=1         passed on to build-base.sh (rebuild the base too)
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
image="${IMAGE:-rrmpc:latest}"
export BASE_IMAGE="${BASE_IMAGE:-rrmpc-base:bookworm}"

log() { printf '[build-image] %s\n' "$*" >&2; }
t0=$(date +%s)

case "$BASE_IMAGE" in
    rrmpc-base:*) "$here/build-base.sh" ;;
esac
t1=$(date +%s)
"$here/wheelhouse.sh"
t2=$(date +%s)

rev="$(git -C "$root" rev-parse HEAD 2>/dev/null || echo unknown)"
if [[ -n "$(git -C "$root" status --porcelain -- agents models plant attacker orchestrator scenario wire pyproject.toml docker/compose-orchestrator.sh docker/Dockerfile 2>/dev/null)" ]]; then
    rev="$rev-dirty"
fi
old_id="$(docker image inspect -f '{{.Id}}' "$image" 2>/dev/null || true)"
log "docker build -t $image from $BASE_IMAGE (revision $rev)"
# The classic builder: this engine has no BuildKit/buildx, and nothing here needs it.
DOCKER_BUILDKIT=0 docker build --quiet -t "$image" \
    --build-arg "BASE_IMAGE=$BASE_IMAGE" --build-arg "GIT_REVISION=$rev" \
    -f "$here/Dockerfile" "$root" 2> >(grep -vE 'legacy builder is deprecated|BuildKit is currently disabled|DOCKER_BUILDKIT=0 *$|environment-variable\.$|^$' >&2) >/dev/null
new_id="$(docker image inspect -f '{{.Id}}' "$image")"
if [[ -n "$old_id" && "$old_id" != "$new_id" ]]; then
    docker image rm "$old_id" >/dev/null 2>&1 || true   # the untagged previous build
fi
t3=$(date +%s)
size="$(docker image inspect -f '{{.Size}}' "$image" | awk '{printf "%.0f MB", $1/1e6}')"
log "done: $image $size; base $((t1 - t0)) s, wheels $((t2 - t1)) s, build $((t3 - t2)) s, total $((t3 - t0)) s"
