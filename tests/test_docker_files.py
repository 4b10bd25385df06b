"""Static checks of the container build and the compose demos (no docker here).

The compose files (docker-compose.yml, the AUV; docker-compose.fleet.yml, the
fleet; docker-compose.mesh.yml, the fleet across three networks) are read with
PyYAML when it is installed, else with the small reader below, which handles
the plain block style the files keep to; when PyYAML is there the two must agree.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from rrmpc.wire.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"
FLEET_COMPOSE = ROOT / "docker-compose.fleet.yml"
MESH_COMPOSE = ROOT / "docker-compose.mesh.yml"
JAM_COMPOSE = ROOT / "docker-compose.jam.yml"
COMPOSE_FILES = {"auv": COMPOSE, "fleet": FLEET_COMPOSE}
DOCKER = ROOT / "docker"

# compose service -> the role it runs (the orchestrator is the remaining service).
SERVICE_ROLES = {
    "auv": {"plant": "plant", "controller": "controller/auv", "attacker": "attacker"},
    "fleet": {"plant": "plant", "attacker": "attacker",
              **{f"veh{i}": f"controller/veh/{i}" for i in range(1, 5)}},
}
DEFAULT_SCENARIO = {"auv": "auv-long-dos", "fleet": "fleet-thesis"}
ROLE_PACKAGES = {"agents", "plant", "attacker", "orchestrator"}
IMAGE = "rrmpc:latest"
ENTRY = "compose-orchestrator"  # docker/compose-orchestrator.sh, in the image
SECRETS = "/secrets"
LOCAL_BASE = "rrmpc-base:bookworm"  # docker/build-base.sh, where no registry is reachable
DEFAULT_BASE = "python:3.11-slim"  # the official image, the Dockerfile's and the compose files' default
RUN_TOKEN = "@RUN@"  # compose-orchestrator puts a fresh run token for it


# --- a reader for the YAML subset docker-compose.yml uses -------------------

def _strip_comment(line: str) -> str:
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def _scalar(text: str):
    text = text.strip()
    if text.startswith("[") and text.endswith("]"):
        try:
            return json.loads(text)
        except ValueError:
            inner = text[1:-1].strip()
            return [_scalar(part) for part in inner.split(",")] if inner else []
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if text in ("true", "false"):
        return text == "true"
    if text in ("null", "~", ""):
        return None
    if re.fullmatch(r"-?\d+", text):
        return int(text)
    return text


def mini_yaml(text: str):
    lines = []
    for raw in text.splitlines():
        line = _strip_comment(raw)
        if line.strip():
            lines.append((len(line) - len(line.lstrip(" ")), line.strip()))

    def block(i: int, indent: int):
        if lines[i][1].startswith("- "):
            out = []
            while i < len(lines) and lines[i][0] == indent and lines[i][1].startswith("- "):
                out.append(_scalar(lines[i][1][2:]))
                i += 1
            return out, i
        out = {}
        while i < len(lines) and lines[i][0] == indent:
            key, sep, rest = lines[i][1].partition(":")
            assert sep, f"not a mapping line: {lines[i][1]!r}"
            key, rest = key.strip(), rest.strip()
            i += 1
            if rest in (">-", ">", "|", "|-"):
                parts = []
                while i < len(lines) and lines[i][0] > indent:
                    parts.append(lines[i][1])
                    i += 1
                out[key] = (" " if rest.startswith(">") else "\n").join(parts)
                if not rest.endswith("-"):
                    out[key] += "\n"
            elif rest:
                out[key] = _scalar(rest)
            elif i < len(lines) and (lines[i][0] > indent or
                                     (lines[i][0] == indent and lines[i][1].startswith("- "))):
                out[key], i = block(i, lines[i][0])
            else:
                out[key] = None
        return out, i

    doc, end = block(0, lines[0][0])
    assert end == len(lines), f"unparsed from line {lines[end][1]!r}"
    return doc


@pytest.fixture(scope="module", params=sorted(COMPOSE_FILES))
def demo(request) -> str:
    """Which compose file: 'auv' (docker-compose.yml) or 'fleet' (docker-compose.fleet.yml)."""
    return request.param


def read_compose(path: Path) -> dict:
    text = path.read_text()
    doc = mini_yaml(text)
    try:
        import yaml  # type: ignore[import-untyped]
    except ImportError:
        return doc
    assert yaml.safe_load(text) == doc, f"{path.name}: the fallback reader disagrees with PyYAML"
    return doc


@pytest.fixture(scope="module")
def compose(demo) -> dict:
    return read_compose(COMPOSE_FILES[demo])


@pytest.fixture(scope="module")
def services(compose) -> dict:
    return compose["services"]


def argv(service: dict) -> list[str]:
    command = service["command"]
    return list(command) if isinstance(command, list) else shlex.split(command)


def rrmpc_argv(orchestrator: dict) -> list[str]:
    """The orchestrator's ``rrmpc run ...`` behind its entry point ``compose-orchestrator``."""
    args = argv(orchestrator)
    assert args[0] == ENTRY, args
    return args[1:]


def option(args: list[str], name: str) -> str:
    assert name in args, f"{name} missing from {args}"
    return args[args.index(name) + 1]


def default(value: str) -> str:
    """A compose value with every ${VAR:-default} replaced by its default."""
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", value)


def expected_roles(scenario: str) -> dict[str, str]:
    """role -> module, as the orchestrator waits for them (the system's layout)."""
    from rrmpc.orchestrator.runner import ROLE_MODULE
    from rrmpc.orchestrator.scenarios import load_scenario
    from rrmpc.orchestrator.system import system_of

    scn = load_scenario(scenario)
    return {role: ROLE_MODULE for role in system_of(scn).layout(scn).roles}


# --- compose files ---------------------------------------------------------

def test_mini_yaml_reader_handles_the_subset():
    doc = mini_yaml(
        "a:\n  b: 1   # note\n  c: >-\n    x y\n    z\n  d:\n    - p\n    - 'q # r'\n"
        "  e: [\"u\", \"v, w\"]\n  f: true\n"
    )
    assert doc == {"a": {"b": 1, "c": "x y z", "d": ["p", "q # r"], "e": ["u", "v, w"], "f": True}}


def test_services_are_the_roles(demo, services):
    assert set(services) == {"orchestrator", *SERVICE_ROLES[demo]}


def test_services_are_the_roles_the_orchestrator_waits_for(demo, services):
    orch = rrmpc_argv(services["orchestrator"])
    scenario = default(orch[2])
    assert scenario == DEFAULT_SCENARIO[demo], orch
    roles = expected_roles(scenario)
    assert sorted(roles) == sorted(SERVICE_ROLES[demo].values())
    for service, role in SERVICE_ROLES[demo].items():
        args = argv(services[service])
        assert args[:3] == ["python", "-m", roles[role]], (service, args)
        assert option(args, "--role") == role, service


def test_default_method_fits_the_system(demo, services):
    from rrmpc.scenario import AUV_METHODS, FLEET_METHODS

    method = default(option(rrmpc_argv(services["orchestrator"]), "--method"))
    assert method in (FLEET_METHODS if demo == "fleet" else AUV_METHODS), method


def test_every_service_runs_the_one_image_the_orchestrator_builds(services):
    """`compose up` builds rrmpc:latest once (the orchestrator's build:); no role pulls or builds."""
    for name, svc in services.items():
        assert svc["image"] == IMAGE, name
        assert svc.get("init") is True, f"{name}: needs init so SIGTERM reaches Python as PID 1"
        assert svc["hostname"] == name, name
        if name == "orchestrator":
            assert svc["build"] == {"context": ".", "dockerfile": "docker/Dockerfile",
                                    "args": {"BASE_IMAGE": "${BASE_IMAGE:-" + DEFAULT_BASE + "}",
                                             "GIT_REVISION": "${GIT_REVISION:-unknown}"}}, svc["build"]
            assert "pull_policy" not in svc, "compose builds the orchestrator's image when it is missing"
        else:
            assert "build" not in svc, f"{name}: one build, the orchestrator's"
            assert svc["pull_policy"] == "never", name


def test_role_commands_run_the_design_role_packages(services):
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packaged = set(pyproject["tool"]["setuptools"]["packages"])
    for service, svc in services.items():
        if service == "orchestrator":
            continue
        args = argv(svc)
        assert args[:2] == ["python", "-m"], (service, args)
        module = args[2]
        assert module == "rrmpc.orchestrator.role", (service, module)
    # The role packages of the design are installed under the rrmpc import root.
    for top in ROLE_PACKAGES:
        assert f"rrmpc.{top}" in packaged, top
        assert pyproject["tool"]["setuptools"]["package-dir"][f"rrmpc.{top}"] == top, top
        assert (ROOT / top / "__init__.py").is_file(), top
    orch = rrmpc_argv(services["orchestrator"])
    assert orch[:2] == ["rrmpc", "run"], orch
    script = pyproject["project"]["scripts"]["rrmpc"]
    assert script.split(".")[:2] == ["rrmpc", "orchestrator"], script
    assert option(orch, "--launch") == "external"


def test_roles_join_the_orchestrators_router(services):
    """TLS to the service name, which the router's certificate names; each role's own files from the volume."""
    orch = rrmpc_argv(services["orchestrator"])
    listen = option(orch, "--listen")
    m = re.fullmatch(r"tcp/0\.0\.0\.0:(\d+)", listen)
    assert m, listen
    run_id = option(orch, "--run-id")
    assert run_id.endswith("-" + RUN_TOKEN), "a fresh run id per start"
    assert option(orch, "--secrets-dir") == SECRETS
    tls_hosts = [orch[i + 1] for i, a in enumerate(orch) if a == "--tls-host"]
    assert tls_hosts == ["orchestrator"], tls_hosts
    for flag in ("--insecure", "--no-tls"):
        assert flag not in orch, "the demos run secure"
    hc = services["orchestrator"]["healthcheck"]["test"]
    assert m.group(1) in " ".join(hc), "the health check must probe the router's port"
    for service, svc in services.items():
        if service == "orchestrator":
            continue
        args = argv(svc)
        assert "--run-id" not in args, f"{service}: the run id is the one in the volume ({SECRETS}/run-id)"
        assert option(args, "--mode") == "client", service
        endpoint = option(args, "--connect")
        assert endpoint == f"tls/orchestrator:{m.group(1)}", service
        assert endpoint.split("/")[1].split(":")[0] in tls_hosts, service
        assert option(args, "--secrets-dir") == SECRETS, service
        for flag in ("--zenoh-config", "--keys", "--run-nonce"):
            assert flag not in args, f"{service}: {flag} comes from --secrets-dir"
        depends = svc["depends_on"]
        assert depends == {"orchestrator": {"condition": "service_healthy"}}, service


def test_private_network_runs_mount_and_secrets_volume(compose, services):
    networks = compose["networks"]
    for name, svc in services.items():
        assert svc["networks"], name
        for net in svc["networks"]:
            assert networks[net]["driver"] == "bridge", net
            assert networks[net]["internal"] is True, net
        assert "ports" not in svc, f"{name}: nothing is published on the host"
        if name != "orchestrator":
            # Same mount point everywhere: the role configs name /secrets/... paths.
            assert svc["volumes"] == [f"secrets:{SECRETS}:ro"], f"{name}: reads its credentials, writes nothing"
    orch = services["orchestrator"]
    assert orch["volumes"] == ["./runs:/runs", f"secrets:{SECRETS}"]
    assert option(rrmpc_argv(orch), "--out").startswith("/runs/")
    assert compose["volumes"] == {"secrets": None}, "a named volume, created by compose, private to the project"


def test_fleet_file_follows_the_auv_files_conventions():
    """Same network, health check, grace periods; role services alike but for command and hostname."""
    auv = read_compose(COMPOSE)
    fleet = read_compose(FLEET_COMPOSE)
    assert fleet["networks"] == auv["networks"]
    a_orch, f_orch = auv["services"]["orchestrator"], fleet["services"]["orchestrator"]
    assert {k: v for k, v in f_orch.items() if k != "command"} == \
           {k: v for k, v in a_orch.items() if k != "command"}
    shape = {k: v for k, v in auv["services"]["plant"].items() if k not in ("command", "hostname")}
    for name, svc in fleet["services"].items():
        if name != "orchestrator":
            assert {k: v for k, v in svc.items() if k not in ("command", "hostname")} == shape, name


def test_demos_keep_apart():
    """Different run ids and result directories, so the two never mix (plain `up` included)."""
    orch = {demo: rrmpc_argv(read_compose(path)["services"]["orchestrator"]) for demo, path in COMPOSE_FILES.items()}
    assert option(orch["auv"], "--run-id") != option(orch["fleet"], "--run-id")
    # compose-demo.sh names runs/compose-<X>/<time> after docker-compose.<X>.yml; plain `up` uses the
    # default, where the entry point puts a fresh run token for @RUN@ (a second `up` needs no cleanup).
    assert default(option(orch["auv"], "--out")) == "/runs/compose/" + RUN_TOKEN
    assert default(option(orch["fleet"], "--out")) == "/runs/compose-fleet/" + RUN_TOKEN
    mesh = rrmpc_argv(read_compose(MESH_COMPOSE)["services"]["orchestrator"])
    assert option(mesh, "--run-id") not in {option(orch[d], "--run-id") for d in orch}
    assert default(option(mesh, "--out")) == "/runs/compose-mesh/" + RUN_TOKEN
    jam = rrmpc_argv(read_compose(JAM_COMPOSE)["services"]["orchestrator"])
    assert option(jam, "--run-id") not in {option(orch[d], "--run-id") for d in orch}
    assert default(option(jam, "--out")) == "/runs/compose-jam/" + RUN_TOKEN


# --- the compose tools themselves -------------------------------------------------

def _compose_tool() -> list[str] | None:
    """``docker compose`` (v2) where it answers, else ``docker-compose`` (v1), else None."""
    import shutil

    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True,
                                                 timeout=30).returncode == 0:
        return ["docker", "compose"]
    return ["docker-compose"] if shutil.which("docker-compose") else None


@pytest.mark.skipif(_compose_tool() is None, reason="no compose tool here (docker compose or docker-compose)")
@pytest.mark.parametrize("path", [COMPOSE, FLEET_COMPOSE, MESH_COMPOSE, JAM_COMPOSE], ids=lambda p: p.name)
def test_compose_tool_accepts_the_file(path: Path) -> None:
    """The tool here (v2 where it exists, else v1) parses and validates every file (no daemon needed)."""
    tool = _compose_tool()
    assert tool is not None
    res = subprocess.run([*tool, "--project-directory", str(ROOT), "-f", str(path), "config", "-q"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert res.returncode == 0, f"{' '.join(tool)} config: {res.stderr.strip()}"


# --- real-link jamming (docker-compose.jam.yml) -----------------------------------

def test_jam_file_runs_the_scenarios_jam_from_the_roles_namespace():
    """The jammer shares the jammed role's network namespace with NET_ADMIN and runs the jammer
    module for the role the default scenario jams; every role connects over the scenario's UDP."""
    from rrmpc.orchestrator.scenarios import load_scenario

    jam = read_compose(JAM_COMPOSE)
    services = jam["services"]
    orch = rrmpc_argv(services["orchestrator"])
    scn = load_scenario(default(orch[2]))
    assert scn.network is not None and scn.network.transport == "udp" and scn.clock == "realtime"
    [planned] = scn.network.jam
    assert set(services) == {"orchestrator", "plant", "controller", "attacker", "jammer"}
    assert option(orch, "--launch") == "external" and option(orch, "--listen").startswith("udp/")
    port = option(orch, "--listen").rsplit(":", 1)[1]
    for name in ("plant", "controller", "attacker"):
        args = argv(services[name])
        assert option(args, "--connect") == f"udp/orchestrator:{port}", name
        assert option(args, "--role") == SERVICE_ROLES["auv"][name]
    jammer = services["jammer"]
    jargs = argv(jammer)
    assert jargs[:3] == ["python", "-m", "rrmpc.orchestrator.jammer"]
    assert option(jargs, "--role") == planned.role == SERVICE_ROLES["auv"]["controller"]
    assert option(jargs, "--secrets-dir") == SECRETS and option(jargs, "--dev") == "eth0"
    assert jammer["network_mode"] == "service:controller" and jammer["cap_add"] == ["NET_ADMIN"]
    assert "networks" not in jammer and f"secrets:{SECRETS}" in jammer["volumes"]  # read-write: its records
    assert services["orchestrator"]["healthcheck"]["test"] == ["CMD", "test", "-f", f"{SECRETS}/router-ready"]
    assert jam["networks"] == read_compose(COMPOSE)["networks"]  # private, internal


# --- the fleet across three networks (docker-compose.mesh.yml) ---------------

MESH_ROUTERS = {"r1": 1, "r2": 2}  # router service -> its network (network 0's is the orchestrator's)
BACKBONE = "backbone"


@pytest.fixture(scope="module")
def mesh_compose() -> dict:
    return read_compose(MESH_COMPOSE)


@pytest.fixture(scope="module")
def mesh_plan(mesh_compose):
    """The orchestrator's plan, from its own command (what it computes when it starts)."""
    from rrmpc.orchestrator.mesh import plan_mesh

    orch = rrmpc_argv(mesh_compose["services"]["orchestrator"])
    scenario = default(orch[2])
    hosts = option(orch, "--mesh-hosts").split(",")
    return plan_mesh(_layout_roles(scenario), int(option(orch, "--mesh")),
                     default(option(orch, "--mesh-topology")), hosts=hosts, external=True)


def _layout_roles(scenario: str) -> tuple[str, ...]:
    from rrmpc.orchestrator.scenarios import load_scenario
    from rrmpc.orchestrator.system import system_of

    scn = load_scenario(scenario)
    return system_of(scn).layout(scn).roles


def test_mesh_services_are_the_fleets_roles_and_two_routers(mesh_compose, mesh_plan):
    services = mesh_compose["services"]
    assert set(services) == {"orchestrator", *SERVICE_ROLES["fleet"], *MESH_ROUTERS}
    orch = rrmpc_argv(services["orchestrator"])
    assert default(orch[2]) == DEFAULT_SCENARIO["fleet"]
    assert option(orch, "--launch") == "external" and option(orch, "--secrets-dir") == SECRETS
    assert mesh_plan.routers == 3 and mesh_plan.topology == "full", "the default: every pair of routers linked"
    # Network n's router is reached by its service name: the orchestrator's for network 0.
    assert list(mesh_plan.hosts) == ["orchestrator", *sorted(MESH_ROUTERS, key=MESH_ROUTERS.get)]
    assert sorted(mesh_plan.networks) == sorted(SERVICE_ROLES["fleet"].values())
    for service, role in SERVICE_ROLES["fleet"].items():
        args = argv(services[service])
        assert args[:3] == ["python", "-m", "rrmpc.orchestrator.role"] and option(args, "--role") == role, service


def test_mesh_each_role_is_on_its_own_network_only(mesh_compose, mesh_plan):
    """Where the orchestrator seats a role, its container is: on that network's bridge and no other,
    connecting to that network's router, started once that router is healthy."""
    services = mesh_compose["services"]
    for service, role in SERVICE_ROLES["fleet"].items():
        n = mesh_plan.networks[role]
        router = mesh_plan.hosts[n]
        svc = services[service]
        assert svc["networks"] == [f"net{n}"], (service, svc["networks"])
        args = argv(svc)
        assert option(args, "--connect") == f"tls/{router}:7447", service
        assert option(args, "--mode") == "client" and option(args, "--secrets-dir") == SECRETS, service
        assert "--run-id" not in args, service
        assert svc["depends_on"] == {router: {"condition": "service_healthy"}}, service
    assert {mesh_plan.networks[r] for r in ("plant", "attacker")} == {0}, "the proxy sits with the orchestrator"
    assert all(mesh_plan.roles_of(n) for n in range(mesh_plan.routers)), "no network without a role"


def test_mesh_routers_are_on_their_network_and_the_backbone(mesh_compose, mesh_plan):
    services, networks = mesh_compose["services"], mesh_compose["networks"]
    assert services["orchestrator"]["networks"] == ["net0", BACKBONE]
    for service, n in MESH_ROUTERS.items():
        svc = services[service]
        assert mesh_plan.hosts[n] == service
        assert svc["networks"] == [f"net{n}", BACKBONE], service
        assert argv(svc) == ["python", "-m", "rrmpc.orchestrator.router", "--secrets-dir", SECRETS,
                             "--network", str(n)], service
        assert svc["volumes"] == [f"secrets:{SECRETS}"], service  # read-write: its record for the orchestrator
        assert "7447" in " ".join(svc["healthcheck"]["test"]), service
        # Started once the routers it links to listen, in either topology.
        linked = {0, *mesh_plan.connects_to(n)}
        for topology in ("full", "line"):
            from rrmpc.orchestrator.mesh import plan_mesh

            linked |= set(plan_mesh(list(mesh_plan.networks), 3, topology).connects_to(n))
        assert svc["depends_on"] == {mesh_plan.hosts[m]: {"condition": "service_healthy"} for m in sorted(linked)}
    on = {net: sorted(name for name, svc in services.items() if net in svc["networks"]) for net in networks}
    assert on[BACKBONE] == sorted(["orchestrator", *MESH_ROUTERS]), "no role on the backbone"
    for n in range(mesh_plan.routers):
        assert on[f"net{n}"] == sorted([mesh_plan.hosts[n], *(s for s, r in SERVICE_ROLES["fleet"].items()
                                                               if mesh_plan.networks[r] == n)]), n
    assert set(networks) == {BACKBONE, *(f"net{n}" for n in range(mesh_plan.routers))}
    for net in networks.values():
        assert net == {"driver": "bridge", "internal": True}


def test_mesh_file_follows_the_fleet_files_conventions(mesh_compose):
    """The orchestrator and the roles as in docker-compose.fleet.yml but for command, networks and whom they wait for."""
    fleet = read_compose(FLEET_COMPOSE)
    services = mesh_compose["services"]
    skip = ("command", "networks")
    assert {k: v for k, v in services["orchestrator"].items() if k not in skip} == \
           {k: v for k, v in fleet["services"]["orchestrator"].items() if k not in skip}
    shape = {k: v for k, v in fleet["services"]["veh1"].items() if k not in (*skip, "hostname", "depends_on")}
    for name, svc in services.items():
        assert svc["hostname"] == name and "ports" not in svc, name
        if name == "orchestrator":
            continue
        assert svc["image"] == IMAGE and svc["pull_policy"] == "never" and svc["init"] is True, name
        if name not in MESH_ROUTERS:
            assert {k: v for k, v in svc.items() if k not in (*skip, "hostname", "depends_on")} == shape, name
    assert mesh_compose["volumes"] == fleet["volumes"]
    f_orch, m_orch = rrmpc_argv(fleet["services"]["orchestrator"]), rrmpc_argv(services["orchestrator"])
    for flag in ("--method", "--launch", "--listen", "--tls-host", "--secrets-dir"):
        assert option(m_orch, flag) == option(f_orch, flag), flag
    assert option(m_orch, "--run-id") == "compose-mesh-" + RUN_TOKEN


# --- Dockerfile and scripts ------------------------------------------------

def test_dockerfile_starts_only_from_its_base_argument():
    """FROM ${BASE_IMAGE} (default python:3.11-slim) or an earlier stage, nothing else."""
    text = (DOCKER / "Dockerfile").read_text()
    assert re.search(r"^ARG BASE_IMAGE=" + re.escape(DEFAULT_BASE) + "$", text, re.MULTILINE)
    assert text.index("ARG BASE_IMAGE=") < text.index("FROM ")
    stages: set[str] = set()
    froms = []
    for line in text.splitlines():
        m = re.match(r"\s*FROM\s+(\S+)(?:\s+AS\s+(\S+))?", line, re.IGNORECASE)
        if m:
            froms.append(m.group(1))
            assert m.group(1) == "${BASE_IMAGE}" or m.group(1) in stages, line
            if m.group(2):
                stages.add(m.group(2))
    assert froms and froms[-1] == "${BASE_IMAGE}"


def test_build_context_is_the_sources_and_the_wheelhouse():
    """.dockerignore lets in only what the Dockerfile copies; every COPY source is let in."""
    rules = [r for r in (ROOT / ".dockerignore").read_text().splitlines() if r and not r.startswith("#")]
    assert rules[0] == "*", "a whitelist: everything else (.git, .venv, runs/, the rootfs cache) stays out"
    allowed = {r[1:] for r in rules if r.startswith("!")}
    text = re.sub(r"\\\n", " ", (DOCKER / "Dockerfile").read_text())
    for line in text.splitlines():
        m = re.match(r"\s*COPY\s+(?!--from)(.+)\s+\S+$", line)
        if m:
            for src in m.group(1).split():
                src = src.rstrip("/")
                assert src in allowed or any(src.startswith(a + "/") for a in allowed), f"{src} is not in the context"
    assert "docker/wheels" in allowed and not {".git", ".venv", "runs", "docker/context"} & allowed
    assert (DOCKER / "wheels" / "README.md").is_file(), "the wheelhouse folder exists in a fresh clone"
    gitignore = (ROOT / ".gitignore").read_text().split()
    assert "docker/wheels/*" in gitignore and "!docker/wheels/README.md" in gitignore


def test_dockerfile_installs_from_wheels_only():
    text = (DOCKER / "Dockerfile").read_text()
    joined = re.sub(r"\\\n", " ", text)
    installs = re.findall(r"pip install[^&\n]*", joined)
    assert installs
    for cmd in installs:
        assert "--no-index" in cmd, cmd
    assert "make wheelhouse" in text, "an empty wheelhouse fails the build with the command that fills it"


def test_build_base_debootstraps_and_imports():
    text = (DOCKER / "build-base.sh").read_text()
    assert "debootstrap --variant=minbase" in text
    assert "docker import" in text and LOCAL_BASE.split(":")[0] in text
    assert "FORCE" in text
    packages = re.search(r'packages="([^"]+)"', text).group(1).split(",")
    assert {"python3", "python3-venv", "ca-certificates", "iproute2"} <= set(packages)


def test_wheelhouse_reads_dependencies_from_pyproject():
    text = (DOCKER / "wheelhouse.sh").read_text()
    assert "-m pip download" in text
    assert "--abi cp311" in text and "--only-binary=:all:" in text
    assert '"dependencies"' in text, "the wheel list must come from pyproject.toml"
    assert "['project']['dependencies']" in (DOCKER / "Dockerfile").read_text(), "the build installs pyproject's list"
    build = (DOCKER / "build-image.sh").read_text()
    assert "wheelhouse.sh" in build and '--build-arg "BASE_IMAGE=$BASE_IMAGE"' in build
    dockerfile = (DOCKER / "Dockerfile").read_text()
    for pkg in ROLE_PACKAGES | {"wire"}:
        assert f"COPY {pkg} /tmp/src/{pkg}" in dockerfile, pkg


@pytest.mark.parametrize("script", ["build-base.sh", "build-image.sh", "wheelhouse.sh", "compose-demo.sh",
                                    "compose-test.sh", "compose-orchestrator.sh", "compose-outsider.sh"])
def test_scripts_are_executable_bash(script):
    path = DOCKER / script
    assert os.access(path, os.X_OK), f"{script} is not executable"
    subprocess.run(["bash", "-n", str(path)], check=True)


def test_compose_demo_takes_the_compose_file():
    text = (DOCKER / "compose-demo.sh").read_text()
    assert 'files=("$@")' in text and "COMPOSE_FILE" in text
    assert "--project-directory" in text, "./runs must mean the repository's runs/ for every file"
    assert "files=(docker-compose.yml)" in text, "the AUV demo stays the default"


def test_slim_venv_links_duplicate_libraries(tmp_path):
    casadi = tmp_path / "lib" / "python3.11" / "site-packages" / "casadi"
    (casadi / "include").mkdir(parents=True)
    (casadi / "include" / "casadi.h").write_text("/* header */")
    blob = os.urandom(1 << 17)
    for name in ("libx.so", "libx.so.1", "libx.so.1.2.3"):
        (casadi / name).write_bytes(blob)
    (casadi / "liby.so").write_bytes(os.urandom(1 << 17))
    (casadi / "libz.a").write_bytes(b"!<arch>")
    subprocess.run([sys.executable, str(DOCKER / "slim-venv.py"), str(tmp_path)], check=True,
                   capture_output=True)
    assert not (casadi / "include").exists() and not (casadi / "libz.a").exists()
    assert not (casadi / "libx.so.1.2.3").is_symlink()
    for name in ("libx.so", "libx.so.1"):
        assert os.readlink(casadi / name) == "libx.so.1.2.3"
        assert (casadi / name).read_bytes() == blob
    assert not (casadi / "liby.so").is_symlink()


def test_no_hosts_named_in_docker_files():
    domain = re.compile(r"://|\b(?:[a-z0-9-]+\.)+(?:org|io|com|net|dev)\b", re.IGNORECASE)
    for path in [*COMPOSE_FILES.values(), MESH_COMPOSE, *sorted(p for p in DOCKER.iterdir() if p.is_file())]:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            assert not domain.search(line), f"{path.name}:{n}: {line.strip()}"


def test_make_targets_and_gitignore():
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^image:.*\n\t.*docker/build-image\.sh$", makefile, re.MULTILINE)
    assert re.search(r"^wheelhouse:.*\n\t.*docker/wheelhouse\.sh$", makefile, re.MULTILINE)
    assert re.search(r"^compose-test:.*\n\tdocker/compose-test\.sh$", makefile, re.MULTILINE)
    assert re.search(r"^compose-demo: image\n\tdocker/compose-demo\.sh$", makefile, re.MULTILINE)
    assert re.search(r"^compose-fleet-demo: image\n\tdocker/compose-demo\.sh docker-compose\.fleet\.yml$",
                     makefile, re.MULTILINE)
    assert re.search(r"^compose-mesh-demo: image\n\tdocker/compose-demo\.sh docker-compose\.mesh\.yml$",
                     makefile, re.MULTILINE)
    phony = re.search(r"^\.PHONY:(.*)$", makefile, re.MULTILINE).group(1).split()
    assert {"wheelhouse", "image", "compose-demo", "compose-fleet-demo", "compose-mesh-demo", "compose-test"} <= set(phony)
    assert "docker/context/" in (ROOT / ".gitignore").read_text().split()


# --- what the compose services run, on the host ------------------------------

ENTRY_SCRIPT = DOCKER / "compose-orchestrator.sh"
ECHO = [sys.executable, "-c", "import json, os, sys; print(json.dumps([os.environ['RRMPC_RUN_NONCE'], sys.argv[1:]]))"]


def test_image_has_the_orchestrator_entry_point():
    dockerfile = (DOCKER / "Dockerfile").read_text()
    assert f"COPY docker/compose-orchestrator.sh /usr/local/bin/{ENTRY}" in dockerfile


def test_entry_point_empties_the_volume_and_writes_a_fresh_nonce_and_run_id(tmp_path):
    secrets_dir = tmp_path / "secrets"
    secrets_dir.mkdir()
    (secrets_dir / "plant.keys.json").write_text("{} stale")
    (secrets_dir / "old").mkdir()
    env = {k: v for k, v in os.environ.items() if k != "RRMPC_RUN_NONCE"}
    nonces, run_ids = [], []
    for _ in range(2):
        out = subprocess.run(["bash", str(ENTRY_SCRIPT), *ECHO, "--secrets-dir", str(secrets_dir),
                              "--run-id", f"compose-{RUN_TOKEN}", "--out", f"/runs/compose/{RUN_TOKEN}",
                              "--stamp", "@UTC@"], env=env, capture_output=True, text=True, check=True)
        nonce, args = json.loads(out.stdout)
        assert sorted(p.name for p in secrets_dir.iterdir()) == ["run-ended", "run-id", "run-nonce"], \
            "the previous run's files are gone"
        assert (secrets_dir / "run-nonce").read_text() == nonce + "\n"
        for name in ("run-nonce", "run-id", "run-ended"):
            assert (secrets_dir / name).stat().st_mode & 0o777 == 0o600, name
        assert re.fullmatch(r"[0-9a-f]{32}", nonce)
        assert args[:2] == ["--secrets-dir", str(secrets_dir)]
        token = re.fullmatch(r"compose-(\d{8}T\d{6}Z-[0-9a-f]{4})", args[3]).group(1)
        assert args[5] == f"/runs/compose/{token}", "one token for the run id and the results directory"
        assert args[7] == token.split("-")[0], "@UTC@ is the time alone"
        assert (secrets_dir / "run-id").read_text() == args[3] + "\n"
        assert json.loads((secrets_dir / "run-ended").read_text()) == {"run_id": args[3], "code": 0}
        nonces.append(nonce)
        run_ids.append(args[3])
    assert nonces[0] != nonces[1], "a fresh nonce per start"
    assert run_ids[0] != run_ids[1], "a fresh run id per start"
    out = subprocess.run(["bash", str(ENTRY_SCRIPT), *ECHO, f"--secrets-dir={secrets_dir}"],
                         env={**env, "RRMPC_RUN_NONCE": "given"}, capture_output=True, text=True, check=True)
    assert json.loads(out.stdout)[0] == "given" and (secrets_dir / "run-nonce").read_text() == "given\n"
    assert not (secrets_dir / "run-id").exists(), "no --run-id, no run-id file"


def test_entry_point_passes_the_exit_code_and_marks_the_run_ended(tmp_path):
    res = subprocess.run(["bash", str(ENTRY_SCRIPT), sys.executable, "-c", "import sys; sys.exit(7)",
                          "--secrets-dir", str(tmp_path), "--run-id", "r-@RUN@"], capture_output=True, text=True)
    assert res.returncode == 7
    marker = json.loads((tmp_path / "run-ended").read_text())
    assert marker["code"] == 7 and marker["run_id"].startswith("r-")


def test_entry_point_passes_sigterm_on(tmp_path):
    """compose stop: SIGTERM to the entry point reaches rrmpc run, whose exit code comes back."""
    import signal
    import time

    child = ("import signal, sys, time; signal.signal(signal.SIGTERM, lambda *a: sys.exit(42)); "
             "print('up', flush=True); time.sleep(60)")
    proc = subprocess.Popen(["bash", str(ENTRY_SCRIPT), sys.executable, "-c", child, "--secrets-dir", str(tmp_path)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 42 and time.monotonic() - t0 < 10
    finally:
        if proc.poll() is None:
            proc.kill()
    assert json.loads((tmp_path / "run-ended").read_text())["code"] == 42


@pytest.mark.parametrize("args", [[], ["--secrets-dir", "relative"], ["--secrets-dir", "/"]])
def test_entry_point_needs_an_absolute_secrets_dir(args):
    res = subprocess.run(["bash", str(ENTRY_SCRIPT), *ECHO, *args], capture_output=True, text=True)
    assert res.returncode == 2 and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


def _role(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rrmpc.orchestrator.role", *args], capture_output=True, text=True,
                          timeout=timeout, env={k: v for k, v in os.environ.items() if k != "RRMPC_RUN_NONCE"})


def test_role_secrets_dir_that_stays_empty_is_one_line_exit_2(tmp_path):
    res = _role("--role", "controller/veh/2", "--run-id", "r", "--mode", "client", "--connect",
                "tls/127.0.0.1:9", "--secrets-dir", str(tmp_path), "--connect-timeout", "0.3")
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "controller_veh_2.json5 or controller_veh_2.keys.json" in lines[0] and "0.3 s" in lines[0]


@pytest.mark.parametrize("flag", ["--keys", "--zenoh-config"])
def test_role_secrets_dir_excludes_explicit_files(tmp_path, flag):
    res = _role("--role", "plant", "--run-id", "r", "--secrets-dir", str(tmp_path), flag, str(tmp_path / "x"))
    assert res.returncode == 2 and "--secrets-dir" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_await_secrets_waits_for_complete_files(tmp_path):
    import threading

    from rrmpc.orchestrator.role import RUN_ID_FILE, RUN_NONCE_FILE, await_secrets

    config, keys = tmp_path / "controller_auv.json5", tmp_path / "controller_auv.keys.json"
    config.write_text('{"mode": "client", ')  # half written
    written = threading.Event()

    def finish() -> None:
        keys.write_text("{}")
        (tmp_path / RUN_NONCE_FILE).write_text("abc\n")
        config.write_text('{"mode": "client"}')
        written.set()

    timer = threading.Timer(0.3, finish)
    timer.start()
    try:
        got = await_secrets(tmp_path, "controller/auv", 60.0, "r1")
    finally:
        timer.join()
    assert written.is_set(), "returned before the files were complete"
    assert got == (config, keys, "abc", "r1")
    (tmp_path / RUN_NONCE_FILE).unlink()
    assert await_secrets(tmp_path, "controller/auv", 1.0, "r1").nonce is None
    # No --run-id: the run id is the file's, waited for like the others.
    with pytest.raises(ConfigError, match="no run-id within 0.2 s"):
        await_secrets(tmp_path, "controller/auv", 0.2)
    (tmp_path / RUN_ID_FILE).write_text("compose-x\n")
    assert await_secrets(tmp_path, "controller/auv", 1.0).run_id == "compose-x"
    with pytest.raises(ConfigError, match="--run-id other, but .* holds the secrets of run compose-x"):
        await_secrets(tmp_path, "controller/auv", 1.0, "other")


def test_await_secrets_gives_up_at_once_when_the_run_ended(tmp_path):
    import time

    from rrmpc.orchestrator.role import RUN_ENDED_FILE, RUN_ID_FILE, await_secrets

    (tmp_path / RUN_ID_FILE).write_text("compose-y\n")
    (tmp_path / RUN_ENDED_FILE).write_text('{"run_id": "compose-old", "code": 2}\n')  # another run's: ignored
    with pytest.raises(ConfigError, match="no controller_auv.json5"):
        await_secrets(tmp_path, "controller/auv", 0.3)
    (tmp_path / RUN_ENDED_FILE).write_text('{"run_id": "compose-y", "code": 2}\n')
    t0 = time.monotonic()
    with pytest.raises(ConfigError) as err:
        await_secrets(tmp_path, "controller/auv", 60.0)
    assert time.monotonic() - t0 < 1.0
    assert str(err.value) == ("run compose-y is not there to join: its orchestrator exited with code 2 "
                              "(it refused the run: bad input, see its log); not joining")


@pytest.mark.parametrize("written", ["run-id", "secrets"])
def test_role_of_a_refused_run_exits_2_at_once(tmp_path, written):
    """The orchestrator refused the run: its roles say so in one line and exit 2 within a second or two,
    whether they were still waiting for their files or already trying to reach the router."""
    import threading
    import time

    (tmp_path / "run-id").write_text("compose-z\n")
    marker = tmp_path / "run-ended"
    if written == "secrets":  # the files are there, the router never comes: the marker ends the retries
        (tmp_path / "plant.json5").write_text('{"mode": "client"}')
        from rrmpc.wire.auth import generate_keyrings, write_keyrings

        write_keyrings({"plant": generate_keyrings("compose-z", ["plant"], {})["plant"]}, tmp_path)
        timer = threading.Timer(3.0, marker.write_text, ['{"run_id": "compose-z", "code": 2}\n'])
        timer.start()
    else:
        marker.write_text('{"run_id": "compose-z", "code": 2}\n')
    t0 = time.monotonic()
    res = _role("--role", "plant", "--mode", "client", "--connect", "tcp/127.0.0.1:9", "--secrets-dir", str(tmp_path),
                "--connect-timeout", "60")
    if written == "secrets":
        timer.join()
        assert time.monotonic() - t0 > 3.0, "it was retrying the router"
    assert res.returncode == 2, res.stderr
    assert time.monotonic() - t0 < 15, "no waiting out --connect-timeout"
    lines = res.stderr.strip().splitlines()
    assert lines[-1] == ("rrmpc.orchestrator.role: error: run compose-z is not there to join: its orchestrator "
                         "exited with code 2 (it refused the run: bad input, see its log); not joining"), res.stderr


def test_role_needs_a_run_id_or_a_secrets_dir():
    res = _role("--role", "plant", "--mode", "client", "--connect", "tcp/127.0.0.1:9")
    assert res.returncode == 2
    assert res.stderr.strip() == ("rrmpc.orchestrator.role: error: --run-id is required (or --secrets-dir DIR, whose "
                                  "run-id file names the run)")


def test_tls_host_flag_is_checked(capsys):
    from rrmpc.orchestrator.cli import main

    assert main(["run", "auv-nominal", "--tls-host", "bad name", "--out", "/nonexistent/x"]) == 2
    assert capsys.readouterr().err.strip() == "rrmpc: error: --tls-host: not a host name or address: 'bad name'"


@pytest.mark.slow
def test_compose_flow_on_the_host(tmp_path):
    """The services' commands outside docker: entry point, --tls-host, roles started at once with --secrets-dir."""
    import numpy as np
    from cryptography import x509

    from rrmpc.orchestrator.harness import run_in_process
    from rrmpc.orchestrator.scenarios import load_scenario
    from rrmpc.wire.session import free_tcp_endpoint

    secrets_dir, out = tmp_path / "secrets", tmp_path / "run"
    secrets_dir.mkdir()
    (secrets_dir / "plant.json5").write_text("{}")  # a previous run's leftovers: emptied by the entry point
    port = free_tcp_endpoint().rsplit(":", 1)[1]
    env = {k: v for k, v in os.environ.items() if k != "RRMPC_RUN_NONCE"}
    rrmpc = str(Path(sys.executable).with_name("rrmpc"))
    orch = subprocess.Popen(["bash", str(ENTRY_SCRIPT), rrmpc, "run", "auv-nominal", "--steps", "8", "--quiet",
                             "--no-figures", "--launch", "external", "--run-id", "hostcompose",
                             "--listen", f"tcp/127.0.0.1:{port}", "--tls-host", "orchestrator",
                             "--secrets-dir", str(secrets_dir), "--out", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    roles = {role: subprocess.Popen([sys.executable, "-m", "rrmpc.orchestrator.role", "--role", role,
                                     "--run-id", "hostcompose", "--mode", "client",
                                     "--connect", f"tls/127.0.0.1:{port}", "--secrets-dir", str(secrets_dir),
                                     "--connect-timeout", "120", "--orchestrator-timeout", "60"],
                                    env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for role in ("plant", "controller/auv", "attacker")}
    try:
        _, err = orch.communicate(timeout=300)
        logs = {role: p.communicate(timeout=60)[0] for role, p in roles.items()}
    finally:
        for p in (orch, *roles.values()):
            if p.poll() is None:
                p.kill()
    assert orch.returncode == 0, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] and metrics["authenticated"] and metrics["dropped_invalid_packets"] == 0
    security = json.loads((out / "manifest.json").read_text())["security"]
    assert security["secure"] is True and security["mutual_tls"] is True
    for role, log in logs.items():
        assert "no --run-nonce" not in log and "no --keys" not in log, (role, log)
    cert = x509.load_pem_x509_certificate((secrets_dir / "orchestrator.pem").read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value.get_values_for_type(x509.DNSName)
    assert "orchestrator" in names
    assert "plant.json5" in {p.name for p in secrets_dir.iterdir()}
    ref = run_in_process(load_scenario("auv-nominal").with_overrides(steps=8))
    ref_dir = tmp_path / "ref"
    ref_dir.mkdir()
    ref.finish(ref_dir, 0.0)
    a, b = np.load(out / "trajectory.npz"), np.load(ref_dir / "trajectory.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind in "fc"), k


# --- where a role runs: host name and container id in the manifest -----------

CID = "3f" * 32


@pytest.mark.parametrize("cgroup, mountinfo, expected", [
    # cgroup v1 under docker: the id is in every controller's path
    (f"12:pids:/docker/{CID}\n0::/\n", "", CID),
    # a systemd-driven engine names a scope
    (f"0::/system.slice/docker-{CID}.scope\n", "", CID),
    # cgroup v2, private namespace: only the engine's bind mounts tell
    ("0::/\n", f"612 600 0:52 /var/lib/docker/containers/{CID}/hostname /etc/hostname rw - ext4 /dev/sda1 rw\n", CID),
    # the host: containers' shm mounts are in its table, but not on /etc/hostname
    ("0::/user.slice/session-1.scope\n",
     f"700 25 0:60 / /var/lib/docker/containers/{CID}/mounts/shm rw - tmpfs shm rw\n"
     "26 1 8:1 / / rw - ext4 /dev/sda1 rw\n", None),
    # a foreign cgroup path whose hex part is no container id
    ("4:memory:/process_api/3150c4b2dbfe5c2dd06f824d4516d9cb\n", "", None),
])
def test_container_id_from_cgroup_or_mountinfo(tmp_path, cgroup, mountinfo, expected):
    from rrmpc.wire.runtime import container_id

    (tmp_path / "cgroup").write_text(cgroup)
    (tmp_path / "mountinfo").write_text(mountinfo)
    assert container_id(tmp_path / "cgroup", tmp_path / "mountinfo") == expected
    assert container_id(tmp_path / "absent", tmp_path / "absent") is None


def test_ready_status_carries_host_and_container():
    from rrmpc.orchestrator.status import check_status
    from rrmpc.wire.errors import PacketError
    from rrmpc.wire.runtime import host_identity

    ident = host_identity()
    assert ident["host"] == socket.gethostname()
    check_status("ready", {"pid": 1, "zid": "z", **ident}, lambda *_: None)
    check_status("ready", {"pid": 1, "zid": "z", "host": "veh3", "container": None}, lambda *_: None)
    for bad in ({"host": ""}, {"host": 3}, {"container": "x" * 256}, {"host": "a\nb"}):
        with pytest.raises(PacketError, match="ready's"):
            check_status("ready", {"pid": 1, "zid": "z", **bad}, lambda *_: None)


# --- rrmpc generate compose: a compose file for any generated fleet -----------

def _generate(*args: str) -> subprocess.CompletedProcess[str]:
    rrmpc = str(Path(sys.executable).with_name("rrmpc"))
    return subprocess.run([rrmpc, "generate", *args], capture_output=True, text=True, cwd=ROOT, timeout=120)


@pytest.fixture(scope="module")
def fleet16(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("gen") / "docker-compose.fleet16.yml"
    res = _generate("compose", "--agents", "16", "--topology", "random", "--seed", "3", "--steps", "20",
                    "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    return out, read_compose(out)  # the fallback reader and PyYAML (installed with dask) must agree


def test_generated_compose_has_one_service_per_role(fleet16):
    out, doc = fleet16
    services = doc["services"]
    vehicles = {f"veh{i}": f"controller/veh/{i}" for i in range(1, 17)}
    assert set(services) == {"orchestrator", "plant", "attacker", *vehicles}
    orch = rrmpc_argv(services["orchestrator"])
    scenario = orch[2]
    mount = services["orchestrator"]["volumes"][2]
    source, target, mode = mount.rsplit(":", 2)
    assert target == scenario and mode == "ro" and scenario.startswith("/scenarios/")
    # Relative paths start from the repository's top level: the mount names the scenario written beside --out.
    scenario_file = (ROOT / source).resolve()
    assert scenario_file == out.with_suffix(".toml").resolve()
    roles = expected_roles(str(scenario_file))
    assert sorted(roles) == sorted(["plant", "attacker", *vehicles.values()])
    for service, role in {"plant": "plant", "attacker": "attacker", **vehicles}.items():
        args = argv(services[service])
        assert args == ["python", "-m", roles[role], "--role", role, "--mode", "client",
                        "--connect", "tls/orchestrator:7447", "--secrets-dir", SECRETS], (service, args)


def test_generated_compose_follows_the_fleet_files_conventions(fleet16):
    """Service for service the shape of docker-compose.fleet.yml but for command, host name and the scenario mount."""
    _, gen = fleet16
    fleet = read_compose(FLEET_COMPOSE)
    assert gen["networks"] == fleet["networks"] and gen["volumes"] == fleet["volumes"]
    g_orch, f_orch = gen["services"]["orchestrator"], fleet["services"]["orchestrator"]
    assert {k: v for k, v in g_orch.items() if k not in ("command", "volumes")} == \
           {k: v for k, v in f_orch.items() if k not in ("command", "volumes")}
    assert g_orch["volumes"][:2] == f_orch["volumes"]
    shape = {k: v for k, v in fleet["services"]["veh1"].items() if k not in ("command", "hostname")}
    for name, svc in gen["services"].items():
        if name != "orchestrator":
            assert {k: v for k, v in svc.items() if k not in ("command", "hostname")} == shape, name
            assert svc["hostname"] == name
    g_args, f_args = rrmpc_argv(g_orch), rrmpc_argv(f_orch)
    for flag in ("--launch", "--listen", "--tls-host", "--secrets-dir"):
        assert option(g_args, flag) == option(f_args, flag), flag
    assert option(g_args, "--run-id") == "compose-fleet-random16-" + RUN_TOKEN
    assert default(option(g_args, "--out")) == "/runs/compose-fleet-random16/" + RUN_TOKEN
    assert default(option(g_args, "--method")) == "proposed"


def test_generated_scenario_is_generate_fleets(fleet16, tmp_path):
    """The scenario beside the compose file is the one `rrmpc generate fleet` writes for the same options."""
    out, _ = fleet16
    res = _generate("fleet", "--agents", "16", "--topology", "random", "--seed", "3", "--steps", "20",
                    "--out", str(tmp_path / "f.toml"))
    assert res.returncode == 0, res.stderr
    assert out.with_suffix(".toml").read_text() == (tmp_path / "f.toml").read_text()


def test_generate_compose_of_a_scenario_file(tmp_path):
    res = _generate("fleet", "--agents", "5", "--topology", "line", "--out", str(tmp_path / "f5.toml"))
    assert res.returncode == 0, res.stderr
    res = _generate("compose", "--scenario", str(tmp_path / "f5.toml"), "--method", "standard",
                    "--out", str(tmp_path / "c5.yml"))
    assert res.returncode == 0, res.stderr
    doc = read_compose(tmp_path / "c5.yml")
    assert {s for s in doc["services"] if s.startswith("veh")} == {f"veh{i}" for i in range(1, 6)}
    assert default(option(rrmpc_argv(doc["services"]["orchestrator"]), "--method")) == "standard"
    assert not (tmp_path / "c5.toml").exists(), "the named scenario is mounted, none written"


@pytest.mark.parametrize("args, message", [
    (["--agents", "0"], "agents must be in 1..128 (the largest fleet a scenario may declare), got 0"),
    (["--scenario", "auv-nominal"], "scenario 'auv-nominal' is no fleet scenario (system auv); compose files are for fleets"),
    (["--agents", "4", "--method", "nope"], "--method 'nope': not a fleet preset"),
    (["--agents", "4", "--repo", "/"], "--repo /: no docker/Dockerfile there"),
    ([], "generate compose needs --agents N (or --scenario FILE)"),
    (["--agents", "4", "--scenario", "fleet-thesis"], "--scenario names the fleet; --agents is for a generated one"),
])
def test_generate_compose_bad_input_is_one_line(tmp_path, args, message):
    res = _generate("compose", *args, "--out", str(tmp_path / "c.yml"))
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and message in res.stderr, res.stderr
    assert not (tmp_path / "c.yml").exists()


def test_generate_compose_does_not_overwrite(tmp_path):
    (tmp_path / "c.toml").write_text("")
    res = _generate("compose", "--agents", "2", "--out", str(tmp_path / "c.yml"))
    assert res.returncode == 2 and "exists; not overwriting it" in res.stderr
    assert not (tmp_path / "c.yml").exists()
