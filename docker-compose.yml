# The network demo: each role in its own container on a private bridge
# network, all from the image rrmpc:latest, which the orchestrator's service
# builds from the repository when it is missing (docker/Dockerfile; BASE_IMAGE,
# default python:3.11-slim; the wheelhouse first: make wheelhouse). The
# orchestrator is the Zenoh router the roles connect to, and the container
# whose exit ends the demo.
#
#   docker compose up --exit-code-from orchestrator    # exits with the orchestrator's code
#   SCENARIO=auv-short-dos METHOD=standard RUN_ARGS="--steps 200" docker compose up --exit-code-from orchestrator
#   make compose-demo                                  # + outsider probe and host comparison
#
# Secure like `rrmpc run`: mutual TLS with a fresh CA per run, default-deny
# access control, authenticated packets. The orchestrator's entry point
# compose-orchestrator empties the shared volume `secrets`, writes a fresh run
# nonce and run id there (a fresh token for @RUN@), and `rrmpc run
# --secrets-dir /secrets` writes every role's certificate, key, Zenoh config
# and key ring into it; each role reads its own, and the run id, with
# --secrets-dir /secrets (docker/README.md, "Security"). When the run is over
# (or refused) the entry point writes /secrets/run-ended: a role still waiting
# gives up at once, and a role that served waits for it before exiting, so the
# orchestrator's container exits first.
#
# Results land in ./runs/compose/<run token>/ on the host, new at every start
# (OUT=name: ./runs/name). init: true puts docker-init in front of each role
# as PID 1, so SIGTERM (compose stop/down) reaches Python. Kept to plain block
# style (no anchors) so tests/test_docker_files.py can read it without PyYAML.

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
      compose-orchestrator rrmpc run ${SCENARIO:-auv-long-dos} --method ${METHOD:-proposed}
      --launch external --run-id compose-@RUN@
      --listen tcp/0.0.0.0:7447 --tls-host orchestrator --secrets-dir /secrets
      --out /runs/${OUT:-compose/@RUN@} ${RUN_ARGS:-}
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

  controller:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: controller
    command: python -m rrmpc.orchestrator.role --role controller/auv --mode client --connect tls/orchestrator:7447 --secrets-dir /secrets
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
