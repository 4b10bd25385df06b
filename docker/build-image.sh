#!/usr/bin/env bash
# Build rrmpc:latest without pulling anything:
#   1. the base image (docker/build-base.sh, skipped when it exists),
#   2. wheels of the project's dependencies (read from pyproject.toml) for the
#      base image's platform (CPython 3.11, manylinux x86_64) into
#      docker/context/wheels, from PyPI through pip,
#   3. the project's source into docker/context/src (and the compose demos'
#      orchestrator entry point, docker/compose-orchestrator.sh),
#   4. docker build -f docker/Dockerfile docker/context.
#
#   IMAGE=...      image name (default rrmpc:latest)
#   REFRESH=1      download the wheels again even when requirements are unchanged
#   FORCE=1        passed on to build-base.sh (rebuild the base too)
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
ctx="$here/context"
image="${IMAGE:-rrmpc:latest}"
py="${PYTHON:-python3}"

log() { printf '[build-image] %s\n' "$*" >&2; }
t0=$(date +%s)

"$here/build-base.sh"
t1=$(date +%s)

# --- 2. wheels ---------------------------------------------------------------
mkdir -p "$ctx/wheels"
"$py" - "$root/pyproject.toml" >"$ctx/requirements.txt.new" <<'PY'
import sys, tomllib
with open(sys.argv[1], "rb") as f:
    project = tomllib.load(f)["project"]
print("\n".join(project["dependencies"]))
PY
# The platform of rrmpc-base:bookworm: CPython 3.11, glibc 2.36, x86_64. pip
# does not widen a manylinux_2_X tag to older glibc versions, so list them all.
platform_args=(--python-version 3.11 --implementation cp --abi cp311 --only-binary=:all:
               --platform manylinux2014_x86_64 --platform manylinux2010_x86_64
               --platform manylinux1_x86_64)
for glibc_minor in $(seq 36 -1 5); do
    platform_args+=(--platform "manylinux_2_${glibc_minor}_x86_64")
done
stamp="$( { cat "$ctx/requirements.txt.new"; echo "${platform_args[*]}"; } | sha256sum | cut -d' ' -f1)"
if [[ "${REFRESH:-0}" != 1 && -f "$ctx/wheels/.stamp" && "$(cat "$ctx/wheels/.stamp")" == "$stamp" ]]; then
    log "wheels up to date ($(ls "$ctx/wheels" | grep -c '\.whl$') files; REFRESH=1 downloads again)"
else
    log "downloading wheels for cp311 manylinux x86_64"
    rm -rf "$ctx/wheels"; mkdir -p "$ctx/wheels"
    "$py" -m pip download --quiet --disable-pip-version-check --dest "$ctx/wheels" \
        "${platform_args[@]}" -r "$ctx/requirements.txt.new" pip "setuptools>=68" wheel
    echo "$stamp" >"$ctx/wheels/.stamp"
fi
mv "$ctx/requirements.txt.new" "$ctx/requirements.txt"
t2=$(date +%s)

# --- 3. source ---------------------------------------------------------------
rm -rf "$ctx/src"; mkdir -p "$ctx/src"
cp "$root/pyproject.toml" "$ctx/src/"
if [[ -f "$root/README.md" ]]; then cp "$root/README.md" "$ctx/src/"
else echo "# rrmpc" >"$ctx/src/README.md"; fi   # pyproject names it as the readme
for pkg in agents models plant attacker orchestrator scenario wire; do
    cp -r "$root/$pkg" "$ctx/src/$pkg"
done
find "$ctx/src" \( -name __pycache__ -o -name '*.pyc' \) -prune -exec rm -rf {} +

cp "$here/slim-venv.py" "$ctx/slim-venv.py"
cp "$here/compose-orchestrator.sh" "$ctx/compose-orchestrator.sh"

# Keep the rootfs cache out of what is sent to the daemon.
printf '%s\n' 'rootfs-*' 'rootfs.*' 'debootstrap.log' 'wheels/.stamp' >"$ctx/.dockerignore"

# --- 4. image ----------------------------------------------------------------
rev="$(git -C "$root" rev-parse HEAD 2>/dev/null || echo unknown)"
if [[ -n "$(git -C "$root" status --porcelain -- agents models plant attacker orchestrator scenario wire pyproject.toml docker/compose-orchestrator.sh 2>/dev/null)" ]]; then
    rev="$rev-dirty"
fi
old_id="$(docker image inspect -f '{{.Id}}' "$image" 2>/dev/null || true)"
log "docker build -t $image (revision $rev)"
# The classic builder: this engine has no BuildKit/buildx, and nothing here needs it.
DOCKER_BUILDKIT=0 docker build --quiet -t "$image" \
    --build-arg "GIT_REVISION=$rev" \
    -f "$here/Dockerfile" "$ctx" 2> >(grep -vE 'legacy builder is deprecated|BuildKit is currently disabled|DOCKER_BUILDKIT=0 *$|environment-variable\.$|^$' >&2) >/dev/null
new_id="$(docker image inspect -f '{{.Id}}' "$image")"
if [[ -n "$old_id" && "$old_id" != "$new_id" ]]; then
    docker image rm "$old_id" >/dev/null 2>&1 || true   # the untagged previous build
fi
t3=$(date +%s)
size="$(docker image inspect -f '{{.Size}}' "$image" | awk '{printf "%.0f MB", $1/1e6}')"
log "done: $image $size; base $((t1 - t0)) s, wheels $((t2 - t1)) s, build $((t3 - t2)) s, total $((t3 - t0)) s"
