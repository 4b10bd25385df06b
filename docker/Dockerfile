# rrmpc:latest — every role of the project in one image; the compose file
# picks the role by command. The build context is the repository's top level
# (.dockerignore lets in only the sources, this folder's scripts and the
# wheelhouse); nothing is fetched during the build:
#
#   * the base is BASE_IMAGE: python:3.11-slim by default (the official image),
#     or the locally debootstrapped rrmpc-base:bookworm (docker/build-base.sh)
#     where no registry is reachable; any image with CPython 3.11 and its venv
#     module on x86_64 glibc Linux will do;
#   * every Python package comes from the wheelhouse docker/wheels/ (`make
#     wheelhouse` on the host fills it, docker/wheelhouse.sh), with --no-index.
#
# Built by `docker compose build` / `up` (the compose files' build: section) or
# by docker/build-image.sh (`make image`); docker/README.md.
ARG BASE_IMAGE=python:3.11-slim

# --- stage 1: the dependency venv, from wheels only -------------------------
FROM ${BASE_IMAGE} AS deps
COPY docker/wheels/ /tmp/wheels/
COPY pyproject.toml /tmp/pyproject.toml
COPY docker/slim-venv.py /tmp/slim-venv.py
# Two checks first, each its own short step so that its one line is what a failed build shows.
RUN ls /tmp/wheels/*.whl >/dev/null 2>&1 || { echo "rrmpc build: error: the wheelhouse docker/wheels/ is empty: run 'make wheelhouse' on the host first" >&2; exit 1; }
RUN python3 -c "import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 'rrmpc build: error: BASE_IMAGE has Python ' + sys.version.split()[0] + ', the wheelhouse is for CPython 3.11')"
# The dependency list is pyproject.toml's, read here (nothing duplicated).
RUN python3 -c "import tomllib; print('\n'.join(tomllib.load(open('/tmp/pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
 && python3 -m venv /opt/rrmpc \
 && /opt/rrmpc/bin/pip install --no-cache-dir --no-index --find-links /tmp/wheels --disable-pip-version-check \
        --upgrade pip setuptools wheel \
 && /opt/rrmpc/bin/pip install --no-cache-dir --no-index --find-links /tmp/wheels --disable-pip-version-check \
        -r /tmp/requirements.txt \
 && /opt/rrmpc/bin/python /tmp/slim-venv.py /opt/rrmpc

# --- stage 2: runtime (the wheels stay behind in stage 1) -------------------
FROM ${BASE_IMAGE}
ENV VIRTUAL_ENV=/opt/rrmpc \
    PATH=/opt/rrmpc/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONUNBUFFERED=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib
COPY --from=deps /opt/rrmpc /opt/rrmpc
# The project itself last, so a source change rebuilds only these layers.
COPY pyproject.toml README.md /tmp/src/
COPY agents /tmp/src/agents
COPY models /tmp/src/models
COPY plant /tmp/src/plant
COPY attacker /tmp/src/attacker
COPY orchestrator /tmp/src/orchestrator
COPY scenario /tmp/src/scenario
COPY wire /tmp/src/wire
RUN pip install --no-cache-dir --no-index --no-deps --no-build-isolation --disable-pip-version-check /tmp/src \
 && rm -rf /tmp/src \
 && pip check \
 && pip freeze --all > /opt/rrmpc/requirements.lock \
 && python -c "import zenoh, casadi, numpy, msgpack, matplotlib, rrmpc.agents, rrmpc.models, rrmpc.plant, rrmpc.attacker, rrmpc.orchestrator, rrmpc.scenario, rrmpc.wire"
# The orchestrator service's entry point in the compose demos (fresh secrets
# volume, run id and run nonce per run; docker/README.md).
COPY docker/compose-orchestrator.sh /usr/local/bin/compose-orchestrator
# Last, so a new revision changes only metadata. The image has no git, so
# the revision is handed in (build-image.sh and compose-test.sh pass
# `git rev-parse HEAD`, +"-dirty" when the sources differ from it).
ARG GIT_REVISION=unknown
ENV RRMPC_GIT_REVISION=$GIT_REVISION
LABEL org.opencontainers.image.revision=$GIT_REVISION
WORKDIR /runs
CMD ["rrmpc", "--help"]
