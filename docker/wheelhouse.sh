#!/usr/bin/env bash
# Fill the wheelhouse docker/wheels/ on the host: the wheels of the project's
# dependencies (read from pyproject.toml, nothing duplicated here) for the
# image's platform, not the host's: CPython 3.11, abi cp311, manylinux up to
# glibc 2.36, x86_64, binary wheels only, plus pip, setuptools and wheel.
# docker/Dockerfile installs from there with --no-index; nothing is fetched
# during the build.
#
#   PYTHON=...   the interpreter whose pip downloads (default python3; make
#                wheelhouse passes the project's .venv/bin/python)
#   REFRESH=1    download again even when the requirements are unchanged (a
#                stamp of them skips the download otherwise)
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
wheels="$here/wheels"
py="${PYTHON:-python3}"

log() { printf '[wheelhouse] %s\n' "$*" >&2; }

"$py" -m pip --version >/dev/null 2>&1 || { log "error: $py has no pip (PYTHON=/path/to/python with pip)"; exit 2; }
requirements="$("$py" - "$root/pyproject.toml" <<'PY'
import sys, tomllib
with open(sys.argv[1], "rb") as f:
    project = tomllib.load(f)["project"]
print("\n".join(project["dependencies"]))
PY
)"
# The image's platform: CPython 3.11, glibc 2.36 (bookworm; newer bases run
# these wheels too), x86_64. pip does not widen a manylinux_2_X tag to older
# glibc versions, so list them all.
platform_args=(--python-version 3.11 --implementation cp --abi cp311 --only-binary=:all:
               --platform manylinux2014_x86_64 --platform manylinux2010_x86_64
               --platform manylinux1_x86_64)
for glibc_minor in $(seq 36 -1 5); do
    platform_args+=(--platform "manylinux_2_${glibc_minor}_x86_64")
done
stamp="$( { echo "$requirements"; echo "${platform_args[*]}"; } | sha256sum | cut -d' ' -f1)"
if [[ "${REFRESH:-0}" != 1 && -f "$wheels/.stamp" && "$(cat "$wheels/.stamp")" == "$stamp" ]]; then
    log "up to date: $(ls "$wheels" | grep -c '\.whl$') wheels in docker/wheels (REFRESH=1 downloads again)"
    exit 0
fi
start=$(date +%s)
log "downloading wheels for cp311 manylinux x86_64 into docker/wheels"
find "$wheels" -mindepth 1 -maxdepth 1 ! -name README.md -exec rm -rf {} +
mkdir -p "$wheels"
req_file="$(mktemp)"
trap 'rm -f "$req_file"' EXIT
echo "$requirements" >"$req_file"
"$py" -m pip download --quiet --disable-pip-version-check --dest "$wheels" \
    "${platform_args[@]}" -r "$req_file" pip "setuptools>=68" wheel
echo "$stamp" >"$wheels/.stamp"
log "done in $(( $(date +%s) - start )) s: $(ls "$wheels" | grep -c '\.whl$') wheels, $(du -sm "$wheels" | cut -f1) MB"
