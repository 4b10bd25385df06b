# One-command entry points. Each target creates .venv and installs the project first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test test-fast bench solvers wheelhouse image compose-demo compose-fleet-demo compose-mesh-demo compose-test clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	@# setuptools' notice about an editable install's import finder does not apply here (no
	@# folder named rrmpc shadows the package), so it is filtered out of a new user's first run.
	PYTHONWARNINGS="ignore:Editable installation" $(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

## solvers: compile the NLPs the built-in scenarios solve on generated C (the AUV's, about a minute on 2 cores,
## once; a few seconds when the cache has them). Without it those runs solve uncompiled: the same results, slower.
solvers: $(STAMP)
	@$(BIN)/rrmpc solvers build || echo "make: the NLPs were not compiled: the runs that would load them solve uncompiled (the same results, slower)"

DEMO ?= runs/demo

## demo: the thesis comparisons (chapters 2 and 3) over separate processes and Zenoh; writes runs/demo/
demo: solvers
	@if [ -e $(DEMO) ]; then echo "$(DEMO) exists: remove it or run make demo DEMO=other/dir"; exit 2; fi
	$(BIN)/rrmpc run auv-nominal --method proposed --out $(DEMO)/auv-nominal
	$(BIN)/rrmpc compare auv-short-dos --methods proposed,standard --out $(DEMO)/auv-short-dos
	$(BIN)/rrmpc compare auv-long-dos --methods proposed,proposed-tau,standard --out $(DEMO)/auv-long-dos
	$(BIN)/rrmpc compare fleet-thesis --methods proposed,lengthening-only,dual-only,robust-only,standard,fused --out $(DEMO)/fleet-thesis
	@echo "figures and metrics in $(DEMO)/"

## test: the whole suite, slow and process-level tests included: one pytest worker per core
## (pytest-xdist, a test file per worker), then the tests marked `alone` by themselves
TEST_WORKERS ?= auto
test: solvers
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile -m "not alone"
	$(BIN)/python -m pytest -m alone

test-fast: solvers
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile -m "not slow and not alone"
	$(BIN)/python -m pytest -m "alone and not slow"

## bench: rrmpc bench: solver paths, do-mpc, runtime overhead, 4/16-vehicle scaling -> runs/bench.json (reported, never asserted)
.PHONY: bench
bench: solvers
	PYTHONWARNINGS="ignore:Editable installation" $(BIN)/pip install --quiet -e '.[test,bench]'  # the do-mpc peer
	$(BIN)/rrmpc bench --json runs/bench.json --figures runs/bench

## bench-solvers: every solver path on the same recorded AUV and vehicle instances (reported, never asserted)
.PHONY: bench-solvers
bench-solvers: solvers
	PYTHONWARNINGS="ignore:Editable installation" $(BIN)/pip install --quiet -e '.[test,bench]'  # the do-mpc peer
	$(BIN)/rrmpc bench --only solvers,dompc --json runs/bench-solvers.json

## bench-fleet: start-up, wall per step, memory, realtime misses of 4..128 vehicle processes (reported, never asserted)
.PHONY: bench-fleet
bench-fleet: $(STAMP)
	$(BIN)/rrmpc bench --only scaling --agents 4,16,64,128 --json runs/bench-fleet.json --figures runs/bench-fleet

## jam-demo: real-link jamming, tbf bursts on a veth link into a network namespace (root; experiments/README.md)
.PHONY: jam-demo
JAM_DEMO ?= runs/jam-demo
jam-demo: solvers
	bash experiments/real_link_jamming.sh $(JAM_DEMO)

## bench-mesh: added latency of a router hop on the data packets of realtime runs over 3 routers (reported, never asserted)
.PHONY: bench-mesh
bench-mesh: $(STAMP)
	$(BIN)/python experiments/mesh_latency.py --out runs/mesh-latency.json

## mesh-netns: the 3-router run in three network namespaces linked by veth pairs, bit-identical to one router (root)
.PHONY: mesh-netns
MESH_NETNS ?= runs/mesh-netns
mesh-netns: $(STAMP)
	bash experiments/mesh_netns.sh $(MESH_NETNS)

## wheelhouse: the wheels of the dependencies for the image (CPython 3.11, manylinux x86_64) in docker/wheels/;
## `docker compose up` / `build` needs it, nothing is fetched during the build (docker/README.md)
wheelhouse: $(STAMP)
	PYTHON=$(BIN)/python docker/wheelhouse.sh

## image: the container image rrmpc:latest, built from nothing pulled (docker/README.md)
image: $(STAMP)
	PYTHON=$(BIN)/python docker/build-image.sh

## compose-demo: the network demo, each role in its own container over mutual TLS (docker-compose.yml);
## an outsider container probes the router meanwhile, and the trajectory is compared with the host's (docker/README.md)
compose-demo: image
	docker/compose-demo.sh

## compose-fleet-demo: the fleet demo, one container per vehicle controller (docker-compose.fleet.yml), probed and compared alike
compose-fleet-demo: image
	docker/compose-demo.sh docker-compose.fleet.yml

## compose-mesh-demo: the fleet across three networks, a Zenoh router on each, each role container on its own
## network only (docker-compose.mesh.yml), probed and compared alike
compose-mesh-demo: image
	docker/compose-demo.sh docker-compose.mesh.yml

## compose-jam-demo: the AUV over UDP with the controller's container link jammed for real by a jammer in its
## network namespace (docker-compose.jam.yml; the image needs iproute2: make image builds from the local base)
.PHONY: compose-jam-demo
compose-jam-demo: image
	OUTSIDER=0 HOST_CHECK=0 docker/compose-demo.sh docker-compose.jam.yml

## compose-test: from the local debootstrap base, the image built through compose, the AUV and fleet demos, the
## fleet across three networks, a second plain `up`, a generated 6-vehicle fleet, the router killed mid-run; then
## everything it made removed, and checked (PARTS=mesh: that part alone; docker/README.md)
compose-test: $(STAMP)
	docker/compose-test.sh

clean:
	rm -rf $(VENV) runs build *.egg-info
