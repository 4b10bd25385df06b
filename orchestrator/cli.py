"""The `rrmpc` command line (also `python -m rrmpc.orchestrator`), docs/contracts.md section 5.

  rrmpc run SCENARIO [--method M] [--out DIR] [--seed N] [--steps N] [--clock lockstep|realtime] [--insecure]
                     [--mesh N [--mesh-topology full|line] [--mesh-hosts H0,H1,.. [--mesh-netns NS1,..]]]
  rrmpc compare SCENARIO --methods a,b,... --out DIR
  rrmpc scenarios
  rrmpc generate fleet --agents N [--topology ring|line|random ...] --out FILE.toml
  rrmpc generate compose (--agents N [...] | --scenario FILE.toml) --out FILE.yml
  rrmpc methods [--json]              (every preset of every system and its composition)
  rrmpc design SCENARIO [--json] [--out DIR] [--grid N] [--campaign N [--seed S] [--workers N] [--scheduler ADDR]]
  rrmpc sweep SPEC.toml [--out DIR] [--workers N] [--scheduler ADDR] [--no-figures] [--quiet]
  rrmpc solvers build [SCENARIO ...] [--methods a,b] [--jobs N]   (compile the compiled paths' NLPs ahead)
  rrmpc summarise RUN_DIR [--force]   (rebuild trajectory.npz/metrics.json of a run cut short)
  rrmpc cleanup-network               (remove the jammed links of runs whose orchestrator is gone; root)

Exit codes: 0 success, 1 the run failed (the recording up to the failure is kept),
2 bad input (scenario, flags). Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rrmpc.orchestrator.scenarios import builtin_names, load_scenario
from rrmpc.orchestrator.system import system_of
from rrmpc.scenario import AUV_METHODS, CLOCKS, FLEET_METHODS, Scenario
from rrmpc.wire.errors import CliError, ConfigError


def _version() -> str:
    """The installed distribution's version (``rrmpc --version``)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rrmpc")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def _positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r:.40}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    """An argparse type: an integer >= 0."""
    return 0 if text.strip() == "0" else _positive_int(text)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rrmpc", description="Robust and resilient MPC under DoS attacks, over Zenoh.")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True,
                           metavar="{run,compare,scenarios,methods,generate,design,sweep,bench,solvers,summarise,cleanup-network}")

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("scenario", help="a built-in name (rrmpc scenarios) or a path to a TOML file")
        sp.add_argument("--out", type=Path, help="run directory (default runs/<scenario>-<method>-<time>)")
        sp.add_argument("--seed", type=int, help="override [scenario].seed")
        sp.add_argument("--steps", type=int, help="override [scenario].steps")
        sp.add_argument("--clock", choices=CLOCKS, help="override [scenario].clock")
        sp.add_argument("--in-process", action="store_true",
                        help="close the loop in this process through the pure cores (no Zenoh; lockstep only)")
        sp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
        sp.add_argument("--quiet", action="store_true", help="no progress line")
        sp.add_argument("--insecure", action="store_true",
                        help="open TCP without TLS, certificates or access control (debugging; prints a warning)")
        sp.add_argument("--no-tls", action="store_true",
                        help="plain TCP (or UDP: --listen udp/HOST:PORT) without TLS or access control, packets still "
                             "authenticated (prints a warning)")
        sp.add_argument("--phase-timeout", type=float, metavar="S",
                        help="override [realtime].phase_timeout_s: seconds a lockstep phase may stay open "
                             "before the run ends naming the roles it waits on (default 10)")

    run = sub.add_parser("run", help="run one scenario with one method")
    common(run)
    run.add_argument("--method", help=f"override [scenario].method: a preset (AUV: {', '.join(AUV_METHODS)}; "
                                      f"fleet: {', '.join(FLEET_METHODS)}; rrmpc methods lists their compositions)")
    run.add_argument("--launch", choices=("local", "external"), default="local",
                     help="local: start the role processes here; external: wait for them to connect (compose)")
    run.add_argument("--listen", help="Zenoh endpoint of the embedded router (default a free loopback port)")
    run.add_argument("--run-id", help="run id of the key space rrmpc/<run-id>/ (default random)")
    run.add_argument("--secrets-dir", type=Path,
                     help="where the run's CA certificate and role credentials go (default: <out>/secrets with "
                          "--launch external, a private temporary directory otherwise)")
    run.add_argument("--tls-host", action="append", default=[], metavar="NAME",
                     help="an extra name or address the router's TLS certificate is valid for, e.g. the compose "
                          "service name the roles connect to (repeatable; localhost and the --listen host always are)")
    run.add_argument("--mesh", metavar="N",
                     help="across networks: N routers (the orchestrator's and N-1 router processes) linked to each "
                          "other only, the roles spread over them, each given only its own router (1-8; "
                          "README section Across networks)")
    run.add_argument("--mesh-topology", metavar="full|line",
                     help="with --mesh: every router linked to every other (full, the default) or a line 0-1-2-...")
    run.add_argument("--mesh-hosts", metavar="H0,H1,...",
                     help="with --mesh: each router's IPv4 address, network 0 (the orchestrator's) first "
                          "(default: loopback); with --launch external (required) where each router is reached, "
                          "HOST[:PORT], its roles and the other routers connecting there (docker/README.md)")
    run.add_argument("--mesh-netns", metavar="NS1,NS2,...",
                     help="with --mesh and --mesh-hosts: the Linux network namespaces of networks 1..N-1, whose "
                          "routers and roles start under 'ip netns exec' (root; experiments/mesh_netns.sh)")

    cmp_ = sub.add_parser("compare", help="run several methods on one scenario and overlay them")
    common(cmp_)
    cmp_.add_argument("--methods", required=True, help="comma-separated methods, e.g. proposed,standard")

    sub.add_parser("scenarios", help="list the built-in scenarios")

    meth = sub.add_parser("methods", help="list every method preset and its composition, per system")
    meth.add_argument("--json", action="store_true", help="print the design spaces as JSON")

    gen = sub.add_parser("generate", help="write a fleet scenario on a generated graph (line, ring, random), "
                                          "or a compose file running one (one container per vehicle)")
    gen.add_argument("what", choices=("fleet", "compose"), metavar="{fleet,compose}",
                     help="fleet: the scenario (--out FILE.toml); compose: a compose file (--out FILE.yml) and, "
                          "unless --scenario names one, the generated scenario beside it (FILE.toml)")
    gen.add_argument("--agents", type=int, help="number of vehicles (required unless --scenario)")
    gen.add_argument("--topology", choices=("line", "ring", "random"), default="ring")
    gen.add_argument("--edge-probability", type=float, default=0.3, help="random graphs: P(j -> i)")
    gen.add_argument("--coupling", type=float, default=0.022, help="coupling weight: Q_ji = w I")
    gen.add_argument("--steps", type=int, default=100)
    gen.add_argument("--seed", type=int, default=1)
    gen.add_argument("--alpha", type=float, help="frequency-duration DoS on every neighbour link (Assumption 7)")
    gen.add_argument("--gamma", type=float, help="with --alpha")
    gen.add_argument("--out", type=Path, required=True, help="the file to write (.toml; compose: .yml)")
    gen.add_argument("--scenario", type=Path, help="compose: run this fleet scenario file instead of generating one")
    gen.add_argument("--method", default="proposed", help="compose: the default method (${METHOD:-...}; default "
                                                          "proposed)")
    gen.add_argument("--repo", type=Path, default=Path("."),
                     help="compose: the repository's top level, which the file's relative paths start from "
                          "(default: the current directory)")

    des = sub.add_parser("design", help="terminal ingredients, theorem conditions, regions of attraction (fleet)")
    des.add_argument("scenario", help="a built-in name (rrmpc scenarios) or a path to a TOML file")
    des.add_argument("--out", type=Path, help="output directory (default runs/<scenario>-design-<time>)")
    des.add_argument("--json", action="store_true", help="print design.json to stdout instead of the table")
    des.add_argument("--grid", type=int, default=41, help="region-of-attraction grid points per axis (default 41)")
    des.add_argument("--no-regions", action="store_true", help="skip the region of attraction (and its figure)")
    des.add_argument("--campaign", type=int, metavar="N", help="also run N random closed loops (Monte Carlo)")
    des.add_argument("--campaign-steps", type=int, default=60, help="steps per campaign run (default 60)")
    des.add_argument("--seed", type=int, default=1, help="campaign seed (default 1)")
    des.add_argument("--workers", type=int, metavar="N",
                     help="campaign: Dask workers of the embedded cluster (default one per core; 0: in this process)")
    des.add_argument("--scheduler", metavar="ADDR",
                     help="campaign: an existing Dask scheduler (default: env DASK_SCHEDULER_ADDRESS, else embedded)")

    swp = sub.add_parser("sweep", help="closed loops over a grid or sample of scenario keys x methods x seeds, "
                                        "on Dask (resumable; sweep.csv and figures)")
    swp.add_argument("spec", type=Path, help="the sweep spec (TOML; README section Sweeps)")
    swp.add_argument("--out", type=Path, help="output directory (default runs/sweep-<name>); an existing one resumes")
    swp.add_argument("--workers", type=int, metavar="N",
                     help="worker processes of the embedded Dask LocalCluster (default one per core; 0: in this "
                          "process, no Dask)")
    swp.add_argument("--scheduler", metavar="ADDR",
                     help="an existing Dask scheduler, e.g. tcp://HOST:8786 (default: env DASK_SCHEDULER_ADDRESS, "
                          "else the embedded cluster)")
    swp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    swp.add_argument("--quiet", action="store_true", help="no progress on stderr")

    bench = sub.add_parser("bench", help="benchmark: solver paths, do-mpc, runtime overhead, process-per-agent "
                                         "scaling (reported, never asserted)")
    bench.add_argument("--json", type=Path, metavar="FILE", help="write every figure and the targets' verdicts here")
    bench.add_argument("--only", metavar="SECTIONS",
                       help="comma-separated sections to run: solvers, dompc, overhead, realtime, scaling (default all)")
    bench.add_argument("--agents", default="4,16", metavar="N,N,...",
                       help="scaling: fleet sizes, one process per vehicle (default 4,16; up to 128)")
    bench.add_argument("--steps", type=_positive_int, default=20, help="scaling: lockstep steps per size (default 20)")
    bench.add_argument("--realtime-steps", type=_non_negative_int, default=200,
                       help="scaling: realtime steps per size at the scenario's T_c (default 200; 0: none)")
    bench.add_argument("--repeats", type=_positive_int, default=3,
                       help="solvers, dompc: timed passes over the recorded instances (default 3)")
    bench.add_argument("--figures", type=Path, metavar="DIR", help="draw time per step against N and the solver "
                                                                   "percentiles here")

    solv = sub.add_parser("solvers", help="the compiled solver paths' NLP libraries")
    solv_sub = solv.add_subparsers(dest="solvers_command", required=True, metavar="{build}")
    sb = solv_sub.add_parser("build", help="compile, into the cache, every NLP library the controllers of the "
                                           "scenarios load on a compiled path and the cache lacks (a run "
                                           "with [solver].compile_missing = false solves uncompiled until then)")
    sb.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help="built-in names or TOML paths (default: every built-in scenario)")
    sb.add_argument("--methods", help="comma-separated methods (default: every method of each scenario's system)")
    sb.add_argument("--jobs", type=_positive_int, help="libraries compiled at once (default: the CPU count)")
    summ = sub.add_parser("summarise", help="rebuild trajectory.npz and metrics.json of a run cut short "
                                            "(e.g. a killed orchestrator) from its steps.jsonl")
    summ.add_argument("run_dir", type=Path, help="the run directory (scenario.toml, steps.jsonl)")
    summ.add_argument("--force", action="store_true", help="overwrite an existing metrics.json")

    sub.add_parser("cleanup-network", help="remove the network namespaces, veth pairs and qdiscs a run with a "
                                           "[network] jam left when its orchestrator was killed (root; one line per "
                                           "thing removed; README section Real-link jamming)")
    return p


def _on_sigterm(signum: int, _frame: Any) -> None:
    """SIGTERM ends a run like SIGINT: roles stopped, recording and metrics written."""
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        if args.command == "scenarios":
            return _cmd_scenarios()
        if args.command == "methods":
            return _cmd_methods(args.json)
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "generate":
            return _cmd_generate(args)
        if args.command == "design":
            return _cmd_design(args)
        if args.command == "summarise":
            return _cmd_summarise(args)
        if args.command == "sweep":
            return _cmd_sweep(args)
        if args.command == "bench":
            return _cmd_bench(args)
        if args.command == "solvers":
            return _cmd_solvers_build(args)
        if args.command == "cleanup-network":
            return _cmd_cleanup_network()
        return _cmd_compare(args)
    except (ConfigError, CliError) as exc:
        print(f"rrmpc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rrmpc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (``rrmpc methods | head``): no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _cmd_scenarios() -> int:
    for name in builtin_names():
        scn = load_scenario(name)
        rules = len(scn.attack_rules)
        print(f"{name:18s} {scn.system:6s} {scn.steps:5d} steps  {rules} attack rule(s)  {scn.data['scenario']['description']}")
    return 0


def _cmd_methods(as_json: bool) -> int:
    """Every system's design space: its presets with their full composition, then its axes."""
    from rrmpc.orchestrator.system import registry

    spaces = [s.schema.space for s in registry().values() if s.schema.space is not None]
    if as_json:
        print(json.dumps({sp.system: {"section": sp.section,
                                      "axes": {a.name: a.values for a in sp.axes},
                                      "presets": {name: {"composition": comp, "description": sp.descriptions.get(name, "")}
                                                  for name, comp in sp.presets.items()}}
                          for sp in spaces}, indent=2))
        return 0
    for n, sp in enumerate(spaces):
        names = [a.name for a in sp.axes]
        rows = [[row["method"], *(row[a] for a in names), row["description"]] for row in sp.table()]
        head = ["method", *names, "what it is"]
        widths = [max(len(str(r[c])) for r in [head, *rows]) for c in range(len(head) - 1)]
        print(("\n" if n else "") + f"{sp.system}: [scenario].method selects a preset; a key of [{sp.section}] "
              "overrides one axis")
        for r in [head, *rows]:
            print("  " + "  ".join(f"{str(v):{w}s}" for v, w in zip(r, widths)) + "  " + r[-1])
        for a in sp.axes:
            for value, what in a.values.items():
                print(f"  [{sp.section}] {a.name} = \"{value}\": {what}")
    return 0


def _resolve(args: argparse.Namespace, method: str | None) -> Scenario:
    scn = load_scenario(args.scenario)
    for flag in ("seed", "steps"):
        v = getattr(args, flag)
        if v is not None and v < (1 if flag == "steps" else 0):
            raise CliError(f"--{flag} must be {'>= 1' if flag == 'steps' else '>= 0'}, got {v}")
    scn = scn.with_overrides(method=method, seed=args.seed, steps=args.steps, clock=args.clock)
    if args.phase_timeout is not None and not args.phase_timeout > 0:
        raise CliError(f"--phase-timeout must be > 0, got {args.phase_timeout}")
    if args.in_process and scn.clock != "lockstep":
        raise CliError("--in-process runs only the lockstep clock")
    return scn


def _default_out(scn: Scenario) -> Path:
    return Path("runs") / f"{scn.name}-{scn.method}-{time.strftime('%Y%m%d-%H%M%S')}"


def _execute(scn: Scenario, out: Path, args: argparse.Namespace, *, run_id: str | None = None,
             launch: str = "local", listen: str | None = None, secrets_dir: Path | None = None,
             tls_hosts: Sequence[str] = ()) -> dict[str, Any]:
    """One run into `out`; returns its metrics. Raises SystemExit(1) on a failed run.

    A system's run-level checks (`System.findings`) are printed in one line before the run
    and written to ``design.json`` beside the recording (also when the run fails)."""
    if not args.in_process and launch == "local":
        from rrmpc.orchestrator.runner import role_start_method

        role_start_method()  # a bad $RRMPC_ROLE_START is refused before anything is said or started
    findings = system_of(scn).findings(scn)
    if findings is not None:
        print(f"rrmpc: {findings['summary']} (details: {out / 'design.json'})", file=sys.stderr)
    try:
        _execute_run(scn, out, args, run_id=run_id, launch=launch, listen=listen, secrets_dir=secrets_dir,
                     tls_hosts=tls_hosts)
    finally:
        if findings is not None and out.is_dir():
            (out / "design.json").write_text(json.dumps(findings, indent=1) + "\n")
    metrics = json.loads((out / "metrics.json").read_text())
    if findings is not None:
        metrics["theory"] = {"checked": findings["checked"], "violated": [v["id"] for v in findings["violated"]]}
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    if not args.no_figures:
        _figures(scn, {scn.method: out}, out)
    _summary(scn, metrics, out)
    return metrics


def _execute_run(scn: Scenario, out: Path, args: argparse.Namespace, *, run_id: str | None,
                 launch: str, listen: str | None, secrets_dir: Path | None, tls_hosts: Sequence[str]) -> None:
    """The run itself, in-process or over processes and Zenoh (`_execute`)."""
    from rrmpc.orchestrator.runner import Orchestrator
    from rrmpc.wire.errors import RunError

    if args.in_process:
        _execute_in_process(scn, out)
    else:
        rid = run_id or f"{scn.name[:40]}-{secrets.token_hex(4)}".replace(".", "-")
        from rrmpc.wire.errors import ZenohConfigError

        mesh = _mesh_of(args, scn)
        try:
            Orchestrator(scn, out, rid, listen=listen, launch=launch, progress=not args.quiet,
                         insecure=args.insecure, tls=not args.no_tls, secrets_dir=secrets_dir,
                         tls_hosts=tls_hosts, phase_timeout_s=args.phase_timeout, **mesh).run()
        except ZenohConfigError as exc:  # e.g. the --listen port is taken: bad input, not a failed run
            raise CliError(str(exc)) from None
        except RunError as exc:
            print(f"rrmpc: error: run failed: {exc} (recording so far in {out})", file=sys.stderr)
            raise SystemExit(1) from None


def _figures(scn: Scenario, runs: dict[str, Path], out_dir: Path) -> None:
    """The system's figures of one run, or of several methods overlaid."""
    system_of(scn).figures(scn, runs, out_dir)


def _execute_in_process(scn: Scenario, out: Path) -> None:
    from rrmpc.orchestrator.harness import run_in_process
    from rrmpc.scenario import attack_plan_from_scenario

    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.toml").write_text(scn.to_toml())
    t0 = time.monotonic()
    sink = run_in_process(scn)
    metrics = sink.finish(out, time.monotonic() - t0)
    (out / "attacks.json").write_text(json.dumps({"plan": attack_plan_from_scenario(scn.data).to_json()}, indent=1))
    metrics.update({"complete": True, "error": None, "clock": "lockstep", "in_process": True, "realtime_degraded": False})
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")


def _summary(scn: Scenario, m: dict[str, Any], out: Path) -> None:
    def f(v: Any) -> str:
        if v is None:
            return "n/a"
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, list):
            return "[" + ",".join("T" if x is True else "F" if x is False else str(x) for x in v) + "]"
        return str(v)

    body = "  ".join(f"{k}={f(m.get(k))}" for k in system_of(scn).summary_keys)
    print(f"{scn.name}/{scn.composition.label}: {body}  -> {out}")


def _cmd_run(args: argparse.Namespace) -> int:
    from rrmpc.wire.errors import ZenohConfigError
    from rrmpc.wire.keys import validate_run_id
    from rrmpc.wire.session import zenoh_config

    scn = _resolve(args, args.method)
    if args.run_id is not None:
        try:
            validate_run_id(args.run_id)
        except ValueError as exc:
            raise CliError(f"--run-id: {exc}") from None
    if args.listen is not None:
        try:
            zenoh_config(mode="router", listen=[args.listen])
        except ZenohConfigError as exc:
            raise CliError(f"--listen: {exc}") from None
    for host in args.tls_host:
        if not re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?|\[?[0-9A-Fa-f:.]+\]?", host):
            raise CliError(f"--tls-host: not a host name or address: {host!r}")
    _mesh_of(args, scn)
    if scn.network is not None and scn.network.jam and not args.in_process:
        _network_leftovers(args)
    out = args.out or _default_out(scn)
    _check_out(out)
    _execute(scn, out, args, run_id=args.run_id, launch=args.launch, listen=args.listen,
             secrets_dir=args.secrets_dir, tls_hosts=args.tls_host)
    return 0


def _network_leftovers(args: argparse.Namespace) -> None:
    """A run with a [network] jam whose links are built here: root and iproute2 checked, the leftovers
    of dead runs removed (one line)."""
    from rrmpc.orchestrator.netjam import check_tools, cleanup_network

    if args.launch != "local":
        return  # the roles' own links, jammed by a jammer beside each (rrmpc.orchestrator.jammer)
    check_tools()
    removed = cleanup_network()
    if removed:
        print(f"rrmpc: removed what dead runs left: {'; '.join(removed)}", file=sys.stderr)


def _cmd_cleanup_network() -> int:
    """``rrmpc cleanup-network``: one line per thing removed; nothing left: one line saying so."""
    from rrmpc.orchestrator.netjam import check_tools, cleanup_network

    check_tools()
    removed = cleanup_network()
    for line in removed:
        print(line)
    if not removed:
        print("nothing to remove: no leftovers of a dead run with a [network] jam")
    return 0


def _mesh_of(args: argparse.Namespace, scn: Scenario) -> dict[str, Any]:
    """The `Orchestrator`'s mesh arguments from ``--mesh*``, checked against the run (one-line errors)."""
    from rrmpc.orchestrator.mesh import plan_mesh

    text, topology = getattr(args, "mesh", None), getattr(args, "mesh_topology", None)
    hosts_text, netns_text = getattr(args, "mesh_hosts", None), getattr(args, "mesh_netns", None)
    if text is None:
        for flag, value in (("--mesh-topology", topology), ("--mesh-hosts", hosts_text), ("--mesh-netns", netns_text)):
            if value is not None:
                raise CliError(f"{flag} goes with --mesh N")
        return {}
    if not re.fullmatch(r"[0-9]{1,3}", text.strip()):
        raise CliError(f"--mesh must be a number of routers, got {text!r:.40}")
    routers = int(text)
    if args.in_process:
        raise CliError("--mesh runs the roles as processes over Zenoh routers; not with --in-process")
    external = getattr(args, "launch", "local") != "local"
    hosts = [h.strip() for h in hosts_text.split(",")] if hosts_text is not None else []
    netns = [n.strip() for n in netns_text.split(",")] if netns_text is not None else []
    mesh = plan_mesh(system_of(scn).layout(scn).roles, routers, topology or "full", hosts=hosts, netns=netns,
                     external=external)
    if external:  # the routers are started elsewhere: nothing to check here but the endpoints
        from rrmpc.orchestrator.mesh import external_endpoints

        external_endpoints(mesh, getattr(args, "listen", None))
        return {"mesh_routers": routers, "mesh_topology": topology or "full", "mesh_hosts": hosts}
    from rrmpc.wire.session import free_tcp_endpoint

    if hosts and getattr(args, "listen", None) is not None:
        raise CliError("--mesh-hosts gives every router its address: not with --listen")
    for n, host in enumerate(hosts):
        if n == 0 or not netns:  # a router that runs in this network namespace
            try:
                free_tcp_endpoint(host)
            except OSError as exc:
                raise CliError(f"--mesh-hosts: cannot listen on {host} here: {exc.strerror or exc}") from None
    if netns:
        if os.geteuid() != 0:
            raise CliError("--mesh-netns starts processes under 'ip netns exec': it needs root")
        for name in netns:
            if not Path("/run/netns", name).exists():
                raise CliError(f"--mesh-netns: no network namespace {name} (ip netns list)")
    return {"mesh_routers": routers, "mesh_topology": topology or "full", "mesh_hosts": hosts, "mesh_netns": netns}


def _cmd_generate(args: argparse.Namespace) -> int:
    from rrmpc.orchestrator.generate import fleet_scenario, generated_toml

    if args.what == "fleet":
        for flag in ("scenario", "repo"):
            if getattr(args, flag) != (Path(".") if flag == "repo" else None):
                raise CliError(f"--{flag} is for generate compose")
    if args.out.exists():
        raise CliError(f"--out {args.out} exists; not overwriting it")
    if args.what == "compose" and args.scenario is not None:
        if args.agents is not None:
            raise CliError("--scenario names the fleet; --agents is for a generated one")
        return _cmd_generate_compose(args, load_scenario(str(args.scenario)), args.scenario)
    if args.agents is None:
        raise CliError(f"generate {args.what} needs --agents N" + (" (or --scenario FILE)" if args.what == "compose"
                                                                   else ""))
    if (args.alpha is None) != (args.gamma is None):
        raise CliError("--alpha and --gamma go together")
    attack = None if args.alpha is None else {"kind": "frequency-duration", "alpha": args.alpha, "gamma": args.gamma}
    try:
        scn = fleet_scenario(args.agents, args.topology, coupling_weight=args.coupling, steps=args.steps,
                             seed=args.seed, edge_probability=args.edge_probability, attack=attack)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    graph = [v["neighbors"] for v in scn.data["fleet"]["vehicles"]]
    if args.what == "compose":
        toml = args.out.with_suffix(".toml")
        if toml.exists():
            raise CliError(f"{toml} (the scenario beside --out) exists; not overwriting it")
        return _cmd_generate_compose(args, scn, toml, graph)
    args.out.write_text(generated_toml(scn))
    attacks = ("no attack rule (--alpha A --gamma G adds frequency-duration DoS on every link)" if attack is None
               else f"frequency-duration DoS on every link (alpha {args.alpha}, gamma {args.gamma})")
    print(f"wrote {args.out}: {args.agents} vehicles, {args.topology} graph {graph}, {attacks}")
    return 0


def _cmd_generate_compose(args: argparse.Namespace, scn: Scenario, scenario_file: Path,
                          graph: list[Any] | None = None) -> int:
    """Write the compose file of ``scn`` (and, with ``graph``, the generated scenario to ``scenario_file``)."""
    from rrmpc.orchestrator.generate import compose_file, generated_toml

    repo = args.repo.resolve()
    if not (repo / "docker" / "Dockerfile").is_file():
        raise CliError(f"--repo {args.repo}: no docker/Dockerfile there; run it from the repository's top level "
                       "or give --repo")
    if args.method not in FLEET_METHODS:
        raise CliError(f"--method {args.method!r}: not a fleet preset ({', '.join(FLEET_METHODS)})")
    if not args.out.parent.is_dir():
        raise CliError(f"--out {args.out}: no directory {args.out.parent}")
    rel = os.path.relpath(scenario_file.resolve(), repo)
    out_rel = os.path.relpath(args.out.resolve(), repo)
    try:
        text = compose_file(scn, Path(rel).as_posix(), Path(out_rel).as_posix(), method=args.method)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if graph is not None:
        scenario_file.write_text(generated_toml(scn))
    args.out.write_text(text)
    vehicles = len(scn.data["fleet"]["vehicles"])
    print(f"wrote {args.out}: {vehicles} vehicle controller services (veh1..veh{vehicles}) + orchestrator, plant, "
          f"attacker; scenario {scenario_file}" + (f" ({args.topology} graph {graph})" if graph is not None else ""))
    return 0


def _cmd_design(args: argparse.Namespace) -> int:
    from rrmpc.orchestrator.design import run_design
    from rrmpc.orchestrator.sweep import Executor
    from rrmpc.wire.errors import DesignError

    executor = Executor.choose(args.workers, args.scheduler)
    try:
        return run_design(args.scenario, args.out, args.json, args.campaign, args.seed, args.grid,
                          args.campaign_steps, no_regions=args.no_regions, executor=executor)
    except DesignError as exc:
        raise CliError(str(exc)) from None


def _cmd_sweep(args: argparse.Namespace) -> int:
    from rrmpc.orchestrator.sweep import Executor, run_sweep
    from rrmpc.orchestrator.sweep_spec import load_spec

    executor = Executor.choose(args.workers, args.scheduler)
    spec = load_spec(args.spec)
    out = args.out or Path("runs") / f"sweep-{spec.name}"
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out} exists and is not a directory")
    run_sweep(spec, out, executor, figures=not args.no_figures, quiet=args.quiet)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from rrmpc.orchestrator.bench import SECTIONS, parse_sizes, run_bench

    only = SECTIONS
    if args.only:
        only = tuple(x.strip() for x in args.only.split(",") if x.strip())
        unknown = [x for x in only if x not in SECTIONS]
        if unknown or not only:
            raise CliError(f"--only: unknown section {', '.join(unknown) or '(none)'}; known: {', '.join(SECTIONS)}")
    sizes = parse_sizes(args.agents)
    run_bench(only, repeats=args.repeats, agents=sizes, scaling_steps=args.steps, realtime_steps=args.realtime_steps,
              json_path=args.json, figures_dir=args.figures)
    if args.json:
        print(f"wrote {args.json}")
    return 0


def _cmd_solvers_build(args: argparse.Namespace) -> int:
    from rrmpc.orchestrator.solver_build import build_solvers

    methods = [m.strip() for m in (args.methods or "").split(",") if m.strip()]
    if args.methods is not None and not methods:
        raise CliError("--methods needs at least one method")
    report = build_solvers(args.scenarios, methods, args.jobs)
    if report.compiled:
        print(f"rrmpc solvers build: {len(report.compiled)} compiled in {report.wall_s:.0f} s")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods:
        raise CliError("--methods needs at least one method")
    if len(set(methods)) != len(methods):
        raise CliError(f"--methods lists a method twice: {args.methods}")
    scenarios = {m: _resolve(args, m) for m in methods}  # validate every method before running any
    out = args.out or Path("runs") / f"{scenarios[methods[0]].name}-compare-{time.strftime('%Y%m%d-%H%M%S')}"
    _check_out(out)
    results: dict[str, dict[str, Any]] = {}
    for m in methods:
        results[m] = _execute(scenarios[m], out / m, args)
    if not args.no_figures:
        _figures(scenarios[methods[0]], {m: out / m for m in methods}, out)
    system = system_of(scenarios[methods[0]])
    table = {m: {k: r.get(k) for k in system.summary_keys} for m, r in results.items()}
    headline = system.headline
    base = results[methods[0]][headline]
    for m in methods:
        r = results[m][headline]
        table[m][f"{headline}_ratio_to_{methods[0]}"] = (r / base) if base else None
        table[m].update(_realtime_columns(results[m]))
    (out / "compare.json").write_text(json.dumps({"scenario": scenarios[methods[0]].name, "methods": table},
                                                 indent=2) + "\n")
    degraded = [m for m in methods if results[m].get("realtime_degraded")]
    mark = f" (realtime degraded, their figures are not the method's: {', '.join(degraded)})" if degraded else ""
    print(f"comparison in {out}/compare.json{mark}")
    return 0


def _realtime_columns(metrics: dict[str, Any]) -> dict[str, Any]:
    """A comparison row's realtime columns: the degraded mark and, in the realtime clock, its figures."""
    row: dict[str, Any] = {"realtime_degraded": bool(metrics.get("realtime_degraded"))}
    if metrics.get("clock") == "realtime":
        for key in ("deadline_misses", "deadline_miss_share", "clock_overruns", "clock_overrun_share"):
            row[key] = metrics.get(key)
    return row


def _cmd_summarise(args: argparse.Namespace) -> int:
    from rrmpc.orchestrator.events import STEPS_FILE

    run_dir: Path = args.run_dir
    for name in ("scenario.toml", STEPS_FILE):
        if not (run_dir / name).is_file():
            raise CliError(f"{run_dir} has no {name}: not a run directory of this rrmpc")
    if (run_dir / "metrics.json").exists() and not args.force:
        raise CliError(f"{run_dir} already has metrics.json (a finished run); --force rebuilds it anyway")
    scn = load_scenario(str(run_dir / "scenario.toml"))
    metrics = summarise_run(scn, run_dir)
    print(f"{run_dir}: rebuilt from {STEPS_FILE}: {metrics['completed_steps']} of {scn.steps} steps "
          f"(complete: {str(metrics['complete']).lower()})")
    _summary(scn, metrics, run_dir)
    return 0


def summarise_run(scn: Scenario, run_dir: Path) -> dict[str, Any]:
    """Rebuild ``trajectory.npz``, ``timing.npz`` and ``metrics.json`` of a run from its ``steps.jsonl``.

    Every flushed step's phase reports go back through a fresh `Sink` of the scenario's
    system, exactly as the orchestrator recorded them, so the rebuilt trajectory is the
    run's own up to the last flushed step.

    Parameters
    ----------
    scn : Scenario
        The run's resolved scenario (its ``scenario.toml``).
    run_dir : Path
        The run directory.

    Returns
    -------
    dict
        The metrics written to ``metrics.json``, with ``complete: false`` and
        ``completed_steps``.
    """
    from rrmpc.orchestrator.detection_metrics import LINK_OUTCOMES, LinkLog
    from rrmpc.orchestrator.events import STEPS_FILE, read_steps
    from rrmpc.wire.errors import PacketError

    sink = system_of(scn).sink(scn)
    wall_s = 0.0
    try:
        for k, done, dropped, wall_s, links in read_steps(run_dir / STEPS_FILE):  # noqa: B007 (the last is kept)
            if k >= scn.steps:
                break
            sink_links = getattr(sink, "links", None)
            if isinstance(sink_links, LinkLog):
                sink_links.add(k, {e: v for e, v in links.items() if v in LINK_OUTCOMES})
            sink.record(k, done, dropped)
    except (PacketError, KeyError, TypeError, ValueError) as exc:  # a step the sink cannot read ends the log
        print(f"rrmpc: warning: {STEPS_FILE} unreadable after step {sink.completed}: {exc}", file=sys.stderr)
    n = sink.completed
    if n == 0:
        raise CliError(f"{run_dir / STEPS_FILE} holds no recorded step: nothing to summarise")
    metrics = sink.finish(run_dir, wall_s)
    drops = 0
    events = run_dir / "events.jsonl"
    if events.is_file():
        for line in events.read_text(errors="replace").splitlines():
            try:
                drops += json.loads(line).get("event") == "drop"
            except (ValueError, AttributeError):
                pass
    metrics.update({
        "complete": False,
        "completed_steps": n,
        "error": f"rebuilt by rrmpc summarise: the recording stops after step {n - 1} of {scn.steps}",
        "clock": scn.clock,
        "dropped_invalid_packets": drops,
        "clock_overruns": None,
        "realtime_degraded": None,  # the realtime figures are the orchestrator's, not in steps.jsonl
        "summarised": True,
    })
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out} exists and is not a directory")
    if out.is_dir() and any((out / f).exists() for f in ("metrics.json", "trajectory.npz")):
        raise CliError(f"--out {out} already holds a run; choose a new directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"--out {out}: cannot create the directory: {exc.strerror or exc}") from None


if __name__ == "__main__":
    sys.exit(main())
