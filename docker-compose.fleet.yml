# The fleet demo (chapter 3): the orchestrator, the plant (every vehicle), the
# attacker proxy and one controller container per vehicle (veh1..veh4, roles
# controller/veh/1..4), on a private bridge network, all from the image
# rrmpc:latest, which the orchestrator's service builds when it is missing
# (BASE_IMAGE, default python:3.11-slim; the wheelhouse first: make
# wheelhouse). Same conventions as docker-compose.yml; the orchestrator is the
# Zenoh router and the container whose exit ends the demo.
#
#   docker compose -f docker-compose.fleet.yml up --exit-code-from orchestrator
#   METHOD=standard make compose-fleet-demo            # any fleet preset (rrmpc methods)
#
# Secure like `rrmpc run`, a fresh run id, nonce and credentials per start in
# the volume `secrets` (docker-compose.yml, docker/README.md "Security").
# Results land in ./runs/compose-fleet/<run token>/ on the host (OUT=name:
# ./runs/name). Another fleet: `rrmpc generate compose --agents N ...` writes
# its file (docker/README.md). Plain block style, no anchors
# (tests/test_docker_files.py reads it without PyYAML).

services:
  orchestrator:
    image: rrmpc:latest
    # Built from the repository when the image is missing (`up --build` rebuilds it); the
    # other services run the same image. The wheelhouse must be there: `make wheelhouse`.
    build:
      context: .
      dockerfile: docker/Dockerfile
      args:
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
        GIT_REVISION: ${GIT_REVISION:-unknown}
    init: true
    hostname: orchestrator
    command: >-
      compose-orchestrator rrmpc run fleet-thesis --method ${METHOD:-proposed}
      --launch external --run-id compose-fleet-@RUN@
      --listen tcp/0.0.0.0:7447 --tls-host orchestrator --secrets-dir /secrets
      --out /runs/${OUT:-compose-fleet/@RUN@} ${RUN_ARGS:-}
    volumes:
      - ./runs:/runs
      - secrets:/secrets
    networks:
      - rrmpc
    # Healthy once its Zenoh router accepts TCP connections (TLS comes after
    # the TCP handshake); it listens only after writing every role's files to
    # /secrets, so the roles start on this run's credentials.
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 1).close()"]
      interval: 1s
      timeout: 2s
      retries: 120
    stop_grace_period: 10s

  plant:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: plant
    command: python -m rrmpc.orchestrator.role --role plant --mode client --connect tls/orchestrator:7447 --secrets-dir /secrets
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
    command: python -m rrmpc.orchestrator.role --role attacker --mode client --connect tls/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - rrmpc
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  veh1:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: veh1
    command: python -m rrmpc.orchestrator.role --role controller/veh/1 --mode client --connect tls/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - rrmpc
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  veh2:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: veh2
    command: python -m rrmpc.orchestrator.role --role controller/veh/2 --mode client --connect tls/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - rrmpc
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  veh3:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: veh3
    command: python -m rrmpc.orchestrator.role --role controller/veh/3 --mode client --connect tls/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - rrmpc
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  veh4:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: veh4
    command: python -m rrmpc.orchestrator.role --role controller/veh/4 --mode client --connect tls/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - rrmpc
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

volumes:
  # This run's CA certificate, each role's certificate, key, Zenoh config and
  # key ring, and the run nonce: emptied and rewritten by the orchestrator at
  # every start (compose-orchestrator), read-only in the roles, removed by
  # compose-demo.sh's `down --volumes`.
  secrets:

networks:
  # Private: the containers reach each other by service name and nothing else.
  rrmpc:
    driver: bridge
    internal: true
