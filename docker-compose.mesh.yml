# The fleet across three networks: the fleet demo (docker-compose.fleet.yml)
# with its roles behind three Zenoh routers, one per network, linked to each
# other only over a backbone network (rrmpc run --mesh 3, README "Across
# networks"; docker/README.md "Across networks"):
#
#   net0: the orchestrator (network 0's router, embedded), plant, attacker, veh3
#   net1: r1 (network 1's router), veh1, veh4
#   net2: r2 (network 2's router), veh2
#   backbone: orchestrator, r1, r2 (the routers' links; no role is on it)
#
# Which vehicle sits on which network is the orchestrator's plan
# (orchestrator/mesh.py plan_mesh: plant and attacker on network 0, the
# controllers round robin from network 1), mirrored here; each role container
# is on its own network's bridge only, so it can reach its own router and
# nothing else (every network internal: no route out). The attacker proxy, on
# net0, still forwards every data packet: a packet from veh1 to veh2 goes
# r1 -> orchestrator (proxy) -> r2. The orchestrator writes r1's and r2's
# Zenoh configs (TLS certificates of the run's CA, the access control
# confined to the roles behind each) into the secrets volume and starts no
# router; r1 and r2 start from it (python -m rrmpc.orchestrator.router
# --secrets-dir /secrets --network n) and end with the run.
#
#   docker compose -f docker-compose.mesh.yml up --exit-code-from orchestrator
#   make compose-mesh-demo                      # + outsider probe and host comparison
#   MESH_TOPOLOGY=line make compose-mesh-demo   # r2 linked to r1 only: veh2 two router hops from net0
#
# Same conventions as docker-compose.fleet.yml otherwise (secrets volume,
# fresh run id per start, results in ./runs/compose-mesh/<run token>/). Plain
# block style, no anchors (tests/test_docker_files.py reads it without PyYAML).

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
      --launch external --run-id compose-mesh-@RUN@
      --listen tcp/0.0.0.0:7447 --tls-host orchestrator --secrets-dir /secrets
      --mesh 3 --mesh-topology ${MESH_TOPOLOGY:-full} --mesh-hosts orchestrator,r1,r2
      --out /runs/${OUT:-compose-mesh/@RUN@} ${RUN_ARGS:-}
    volumes:
      - ./runs:/runs
      - secrets:/secrets
    networks:
      - net0
      - backbone
    # Healthy once its Zenoh router accepts TCP connections (TLS comes after
    # the TCP handshake); it listens only after writing every role's and
    # router's files to /secrets, so r1, r2 and the roles start on this run's.
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 1).close()"]
      interval: 1s
      timeout: 2s
      retries: 120
    stop_grace_period: 10s

  r1:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: r1
    command: python -m rrmpc.orchestrator.router --secrets-dir /secrets --network 1
    # read-write: the router leaves its record of the packets it routed there (per-hop latency)
    volumes:
      - secrets:/secrets
    networks:
      - net1
      - backbone
    depends_on:
      orchestrator:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 1).close()"]
      interval: 1s
      timeout: 2s
      retries: 120
    stop_grace_period: 5s

  r2:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: r2
    command: python -m rrmpc.orchestrator.router --secrets-dir /secrets --network 2
    # read-write: the router leaves its record of the packets it routed there (per-hop latency)
    volumes:
      - secrets:/secrets
    networks:
      - net2
      - backbone
    depends_on:
      orchestrator:
        condition: service_healthy
      r1:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 1).close()"]
      interval: 1s
      timeout: 2s
      retries: 120
    stop_grace_period: 5s

  plant:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: plant
    command: python -m rrmpc.orchestrator.role --role plant --mode client --connect tls/orchestrator:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - net0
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
      - net0
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  veh1:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: veh1
    command: python -m rrmpc.orchestrator.role --role controller/veh/1 --mode client --connect tls/r1:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - net1
    depends_on:
      r1:
        condition: service_healthy
    stop_grace_period: 5s

  veh2:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: veh2
    command: python -m rrmpc.orchestrator.role --role controller/veh/2 --mode client --connect tls/r2:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - net2
    depends_on:
      r2:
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
      - net0
    depends_on:
      orchestrator:
        condition: service_healthy
    stop_grace_period: 5s

  veh4:
    image: rrmpc:latest
    pull_policy: never
    init: true
    hostname: veh4
    command: python -m rrmpc.orchestrator.role --role controller/veh/4 --mode client --connect tls/r1:7447 --secrets-dir /secrets
    volumes:
      - secrets:/secrets:ro
    networks:
      - net1
    depends_on:
      r1:
        condition: service_healthy
    stop_grace_period: 5s

volumes:
  # This run's CA certificate, each role's and router's certificate, key and
  # Zenoh config, each role's key ring, and the run nonce: emptied and
  # rewritten by the orchestrator at every start (compose-orchestrator),
  # read-only everywhere else, removed by compose-demo.sh's `down --volumes`.
  secrets:

networks:
  # One bridge per network and the routers' backbone, all private: a container
  # reaches the others of its networks by service name and nothing else.
  net0:
    driver: bridge
    internal: true
  net1:
    driver: bridge
    internal: true
  net2:
    driver: bridge
    internal: true
  backbone:
    driver: bridge
    internal: true
