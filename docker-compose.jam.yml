# Real-link jamming in compose: the AUV over UDP, each role in its own container
# on a private bridge, and the controller's link jammed for real. The service
# `jammer` shares the controller's network namespace (network_mode
# service:controller) with the capability NET_ADMIN and applies the scenario's
# [[network.jam]] schedule (auv-real-link-jam: drop everything the controller
# sends, 0.5 s every 2 s) with tc on the controller's eth0, timed from the run's
# first tick (python -m rrmpc.orchestrator.jammer). The orchestrator plans the
# jam, waits until the jammer is in place before its clock starts, and records
# the jammer's changes (attacks.json, network) and the receivers' detected loss
# against them, per edge (metrics.json, network: precision and recall).
#
#   docker compose -f docker-compose.jam.yml up --exit-code-from orchestrator
#   RUN_ARGS="--steps 110" docker compose -f docker-compose.jam.yml up --exit-code-from orchestrator
#   make compose-jam-demo
#
# UDP, so a datagram jammed is a packet lost: UDP carries no TLS, so the
# scenario sets [security] tls = false (packets keep their MACs; key rings,
# run id and nonce in the secrets volume as in docker-compose.yml). The
# orchestrator's health is the file router-ready its run writes into the
# secrets volume once its router listens (a UDP endpoint takes no connection
# to probe). The image needs iproute2 for the jammer's tc: the local base
# rrmpc-base:bookworm (docker/build-base.sh) has it; python:3.11-slim does not,
# and the jammer then exits 2 with one line saying so. Results land in
# ./runs/compose-jam/<run token>/ (OUT=name: ./runs/name). Kept to plain block
# style (no anchors) so tests/test_docker_files.py can read it without PyYAML.

services:
  orchestrator:
    image: rrmpc:latest
    build:
      context: .
      dockerfile: docker/Dockerfile
      args:
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
        GIT_REVISION: ${GIT_REVISION:-unknown}
    init: true
    hostname: orchestrator
    command: >-
      compose-orchestrator rrmpc run ${SCENARIO:-auv-real-link-jam} --method ${METHOD:-proposed}
      --launch external --run-id compose-jam-@RUN@
      --listen udp/0.0.0.0:7447 --secrets-dir /secrets
      --out /runs/${OUT:-compose-jam/@RUN@} ${RUN_ARGS:-}
    volumes:
      - ./runs:/runs
      - secrets:/secrets
    networks:
      - rrmpc
    healthcheck:
      test: ["CMD", "test", "-f", "/secrets/router-ready"]
      interval: 1s
      timeout: 2s
      retries: 120
    stop_grace_period: 10s

  plant:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: plant
    command: python -m rrmpc.orchestrator.role --role plant --mode client --connect udp/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - rrmpc
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  controller:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: controller
    command: python -m rrmpc.orchestrator.role --role controller/auv --mode client --connect udp/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - rrmpc
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  attacker:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: attacker
    command: python -m rrmpc.orchestrator.role --role attacker --mode client --connect udp/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - rrmpc
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  # In the controller's network namespace: its eth0 is the controller's link.
  # Writes its readiness and its changes into the secrets volume (read-write).
  jammer:
    image: rrmpc:latest
    pull_policy: never
    init: true
    network_mode: "service:controller"
    cap_add:
      - NET_ADMIN
    command: python -m rrmpc.orchestrator.jammer --role controller/auv --dev eth0 --secrets-dir /secrets
    volumes:
      - secrets:/secrets
    depends_on:
      orchestrator:
        condition: service_healthy
      controller:
        condition: service_started
    stop_grace_period: 5s

volumes:
  secrets:

networks:
  rrmpc:
    driver: bridge
    internal: true
