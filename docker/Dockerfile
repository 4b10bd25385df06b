# rrmpc:latest — every role of the project in one image; the compose file
# picks the role by command. Built by docker/build-image.sh with the context
# docker/context/ (wheels/, requirements.txt, src/), nothing pulled: the base
# is the locally debootstrapped rrmpc-base:bookworm (docker/build-base.sh) and
# every Python package comes from the wheels in the context (--no-index).

# --- stage 1: the dependency venv, from wheels only -------------------------
FROM rrmpc-base:bookworm AS deps
COPY requirements.txt /tmp/requirements.txt
COPY wheels/ /tmp/wheels/
COPY slim-venv.py /tmp/slim-venv.py
RUN python3 -m venv /opt/rrmpc \
 && /opt/rrmpc/bin/pip install --no-cache-dir --no-index --find-links /tmp/wheels \
        --upgrade pip setuptools wheel \
 && /opt/rrmpc/bin/pip install --no-cache-dir --no-index --find-links /tmp/wheels \
        -r /tmp/requirements.txt \
 && /opt/rrmpc/bin/python /tmp/slim-venv.py /opt/rrmpc

# --- stage 2: runtime (the wheels stay behind in stage 1) -------------------
FROM rrmpc-base:bookworm
ENV VIRTUAL_ENV=/opt/rrmpc \
    PATH=/opt/rrmpc/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONUNBUFFERED=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib
COPY --from=deps /opt/rrmpc /opt/rrmpc
# The project itself last, so a source change rebuilds only this layer.
COPY src/ /tmp/src/
RUN pip install --no-cache-dir --no-index --no-deps --no-build-isolation /tmp/src \
 && rm -rf /tmp/src \
 && pip check \
 && pip freeze --all > /opt/rrmpc/requirements.lock \
 && python -c "import zenoh, casadi, numpy, msgpack, matplotlib, rrmpc.agents, rrmpc.models, rrmpc.plant, rrmpc.attacker, rrmpc.orchestrator, rrmpc.scenario, rrmpc.wire"
# The orchestrator service's entry point in the compose demos (fresh secrets
# volume and run nonce per run; docker/README.md).
COPY compose-orchestrator.sh /usr/local/bin/compose-orchestrator
# Last, so a new revision changes only metadata. The image has no git, so
# the revision is handed in: build-image.sh passes `git rev-parse HEAD`
# (+"-dirty" when the sources differ from it).
ARG GIT_REVISION=unknown
ENV RRMPC_GIT_REVISION=$GIT_REVISION
LABEL org.opencontainers.image.revision=$GIT_REVISION
WORKDIR /runs
CMD ["rrmpc", "--help"]
