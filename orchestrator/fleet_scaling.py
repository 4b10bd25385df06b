"""Start-up, wall time per step, memory and real-time misses of process-per-agent fleets, per fleet size.

Part of ``rrmpc bench`` (section ``scaling``): ``rrmpc bench --only scaling --agents 4,16,64,128``.

Each N runs one generated fleet (``rrmpc generate fleet --agents N --topology ring
--coupling 0.1 --alpha 2 --gamma 0.3``, seed 1) over separate processes with the lockstep
clock, one after the other, into a temporary directory. Reported, never asserted, per N:

* ``startup_s``: from the orchestrator's start (``Orchestrator.run``) to step 0 recorded
  (every role launched, joined, built and ready, then one step);
* ``ready_s``: from the start to every role ready (step 0 not included), from the run's
  ``metrics.json`` where it says (``startup``), else not known (None);
* ``wall_per_step_s``: from step 0 recorded to the last step recorded, per step;
* ``rss_mb`` / ``pss_mb`` / ``uss_mb``: resident, proportional and unique (private) set size
  (``/proc/PID/smaps_rollup``) of every role process, sampled every half second while the
  steps run, each process's largest sample; given as the total over the role processes (and
  the zygote they were forked from, if any), the mean and max per vehicle controller, and
  the plant, attacker, orchestrator (this process) and zygote apart. RSS counts
  every page a process maps, shared ones included, so it overstates what N processes cost
  together; PSS splits each shared page among its sharers (the totals add up). A vehicle's
  RSS is also given in its two parts, anonymous memory (``Anonymous``: its heap, stacks and
  the zygote's heap it was forked with) and file-backed pages (the rest: the mapped shared
  libraries). The file-backed part is not the code's alone: it depends on how the kernel
  holds the libraries' pages in its page cache (measured: the same code's vehicles mapped
  about 17 MB more of them in the runs right after the environment was installed than in
  every run after the page cache had once been dropped; the README's benchmark section);
* ``startup_cpu_s_roles`` / ``startup_cpu_s_per_vehicle``: CPU seconds (user + system) the
  role processes had used when step 0 was recorded, in all and per vehicle controller;
* ``steps_cpu_share``: while the steps run, the CPU seconds per second used by the role
  processes (and the zygote) and by the orchestrator (this process: its router included),
  and apart by the plant and by the attacker proxy (every data packet of the run passes
  through it: the first to fall behind if one process must be sharded);
* ``cpu_s_per_step``: the same as CPU seconds per step (share times ``wall_per_step_s``),
  the two together (``total``), and the role processes' per vehicle (``roles_per_vehicle``,
  the shared roles' share in it);
* ``attacker_decisions_per_s``: the attacker proxy's decisions (one per data packet it
  forwarded or dropped, ``attacks.json``) per second of stepping, steps after the first;
* ``solve_ms_p50`` / ``solve_ms_p99``: the run's ``metrics.json``;
* the 1-minute load average before and after the run (the machine is shared).

With ``realtime_steps``, each N also runs the same fleet on the realtime clock (T_c of the
scenario, 0.3 s) for that many steps: its deadline misses, clock overruns and tick jitter
from ``metrics.json`` and its ds_mean (`rrmpc bench` compares it with lockstep's when both ran as many steps). `growth_exponent` fits
the lockstep cost per step against N on a log-log scale.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

from rrmpc.orchestrator.generate import fleet_scenario
from rrmpc.orchestrator.runner import Orchestrator
from rrmpc.wire.errors import RunError
from rrmpc.wire.keys import CONTROLLER_PREFIX

#: The generated fleet: `rrmpc generate fleet --topology ring --coupling 0.1 --alpha 2 --gamma 0.3`.
ATTACK = {"kind": "frequency-duration", "alpha": 2.0, "gamma": 0.3}


class Memory(NamedTuple):
    """A process's memory in MB (``/proc/PID/smaps_rollup``).

    ``uss``: its private pages (``Private_Clean`` + ``Private_Dirty``), what it alone costs;
    ``anon``: the part of ``rss`` that no file backs (``Anonymous``); ``file``: the rest of
    ``rss``, the mapped files (the shared libraries)."""

    rss: float
    pss: float
    uss: float
    anon: float
    file: float


def memory_mb(pid: int) -> Memory | None:
    """The memory of process ``pid`` (None: gone or unreadable)."""
    try:
        text = Path(f"/proc/{pid}/smaps_rollup").read_text()
    except OSError:
        return None
    fields = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] in _SMAPS_FIELDS:
            fields[parts[0]] = float(parts[1]) / 1024.0
    if len(fields) < len(_SMAPS_FIELDS):
        return None
    rss, anon = fields["Rss:"], fields["Anonymous:"]
    return Memory(rss, fields["Pss:"], fields["Private_Clean:"] + fields["Private_Dirty:"], anon, rss - anon)


_SMAPS_FIELDS = ("Rss:", "Pss:", "Private_Clean:", "Private_Dirty:", "Anonymous:")


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds process ``pid`` used so far (``/proc/PID/stat``; None: gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Sampler(threading.Thread):
    """Samples the run: the time step 0 is recorded, and each role process's largest RSS/PSS while steps run."""

    def __init__(self, orch: Orchestrator, t0: float) -> None:
        super().__init__(daemon=True)
        self.orch, self.t0 = orch, t0
        self.first_step_s: float | None = None
        self.peak: dict[str, Memory] = {}  # role: each figure's largest sample
        self.startup_cpu_s: dict[str, float] = {}  # each role's CPU seconds when step 0 was recorded
        # (when, CPU s of each role process, CPU s of this process) at the first memory sample and
        # at the last one all the processes of the first were still there at
        self.first_cpu: tuple[float, dict[str, float], float] | None = None
        self.last_cpu: tuple[float, dict[str, float], float] | None = None
        self.stop = threading.Event()

    def run(self) -> None:
        last_memory = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if self.first_step_s is None and self.orch.sink.completed >= 1:
                self.first_step_s = now - self.t0
                for role, p in list(self.orch.children.items()):
                    used = cpu_s(p.pid)
                    if used is not None:
                        self.startup_cpu_s[role] = used
            if self.first_step_s is not None and now - last_memory >= 0.5:
                last_memory = now
                procs = {role: p.pid for role, p in list(self.orch.children.items())}
                procs["orchestrator"] = os.getpid()
                zygote = getattr(self.orch, "zygote", None)
                if zygote is not None:
                    procs["zygote"] = zygote.proc.pid
                cpu = {role: c for role, pid in procs.items() if role != "orchestrator" and (c := cpu_s(pid)) is not None}
                if self.first_cpu is None:
                    self.first_cpu = (now, cpu, time.process_time())
                elif set(cpu) >= set(self.first_cpu[1]):  # every process still there: a span to measure over
                    self.last_cpu = (now, cpu, time.process_time())
                for role, pid in procs.items():
                    m = memory_mb(pid)
                    if m is not None:
                        old = self.peak.get(role)
                        self.peak[role] = m if old is None else Memory(*(max(a, b) for a, b in zip(old, m)))
            self.stop.wait(0.02)


def scaling_scenario(agents: int, steps: int, clock: str = "lockstep") -> Any:
    """The generated ring of ``agents`` vehicles every size is measured on (seed 1)."""
    scn = fleet_scenario(agents, "ring", coupling_weight=0.1, steps=steps, seed=1, attack=dict(ATTACK))
    return scn if clock == "lockstep" else scn.with_overrides(clock=clock)


def measure(agents: int, steps: int, work: Path, clock: str = "lockstep") -> dict[str, Any]:
    """One run of the generated ring of ``agents`` vehicles on ``clock``; its figures (see the module docstring)."""
    scn = scaling_scenario(agents, steps, clock)
    out = work / f"fleet-{agents}-{clock}"
    load_before = os.getloadavg()[0]
    t0 = time.monotonic()
    orch = Orchestrator(scn, out, f"scale{agents}", progress=True, label=f"N={agents}")
    sampler = Sampler(orch, t0)
    sampler.start()
    error = None
    try:
        orch.run()
    except RunError as exc:
        error = str(exc)
    total_s = time.monotonic() - t0
    sampler.stop.set()
    sampler.join()
    metrics = json.loads((out / "metrics.json").read_text())
    walls = [json.loads(line)["wall_s"] for line in (out / "steps.jsonl").read_text().splitlines()]
    peak = sampler.peak
    vehicles = [v for r, v in peak.items() if r.startswith(CONTROLLER_PREFIX)]
    roles = [v for r, v in peak.items() if r != "orchestrator"]  # the role processes and the zygote
    startup = metrics.get("startup") or {}
    vcpu = [c for r, c in sampler.startup_cpu_s.items() if r.startswith(CONTROLLER_PREFIX)]
    steps_cpu: dict[str, float] | None = None
    if sampler.first_cpu is not None and sampler.last_cpu is not None and sampler.last_cpu[0] > sampler.first_cpu[0]:
        span = sampler.last_cpu[0] - sampler.first_cpu[0]
        roles_cpu = sum(sampler.last_cpu[1][r] - c for r, c in sampler.first_cpu[1].items())
        first, last = sampler.first_cpu[1], sampler.last_cpu[1]
        steps_cpu = {"roles": round(roles_cpu / span, 2),
                     "orchestrator": round((sampler.last_cpu[2] - sampler.first_cpu[2]) / span, 2),
                     **{r: round((last[r] - first[r]) / span, 3) for r in ("plant", "attacker") if r in first}}
    wall_per_step = (walls[-1] - walls[0]) / (len(walls) - 1) if len(walls) > 1 else None
    cpu_per_step: dict[str, float] | None = None
    if steps_cpu is not None and wall_per_step is not None:
        cpu_per_step = {r: round(share * wall_per_step, 4) for r, share in steps_cpu.items()}
        cpu_per_step["total"] = round((steps_cpu["roles"] + steps_cpu["orchestrator"]) * wall_per_step, 4)
        cpu_per_step["roles_per_vehicle"] = round(steps_cpu["roles"] * wall_per_step / agents, 5)  # shared roles too
    applied = json.loads((out / "attacks.json").read_text()).get("applied", []) if (out / "attacks.json").exists() else []
    stepping_s = walls[-1] - walls[0] if len(walls) > 1 else 0.0
    decisions = sum(1 for d in applied if isinstance(d, dict) and d.get("k", 0) >= 1)

    def per(role: str) -> dict[str, float] | None:
        if role not in peak:
            return None
        m = peak[role]
        return {"rss_mb": round(m.rss, 1), "pss_mb": round(m.pss, 1), "uss_mb": round(m.uss, 1)}

    realtime = {key: metrics.get(key) for key in REALTIME_KEYS} if clock == "realtime" else {}
    return {
        "agents": agents,
        "steps": steps,
        "clock": clock,
        **realtime,
        "ds_mean_m": metrics.get("ds_mean_m"),
        "complete": metrics.get("complete"),
        "error": error,
        "startup_s": None if sampler.first_step_s is None else round(sampler.first_step_s, 2),
        "ready_s": startup.get("ready_s"),
        "total_s": round(total_s, 2),
        "startup_cpu_s_per_vehicle": round(statistics.mean(vcpu), 3) if vcpu else None,
        "startup_cpu_s_roles": round(sum(sampler.startup_cpu_s.values()), 2),
        "wall_per_step_s": None if wall_per_step is None else round(wall_per_step, 3),
        "processes": len(roles) + 1,
        "total_rss_mb": round(sum(v.rss for v in roles), 1),
        "total_pss_mb": round(sum(v.pss for v in roles), 1),
        "vehicle_rss_mb_mean": round(statistics.mean(v.rss for v in vehicles), 1) if vehicles else None,
        "vehicle_pss_mb_mean": round(statistics.mean(v.pss for v in vehicles), 1) if vehicles else None,
        "vehicle_uss_mb_mean": round(statistics.mean(v.uss for v in vehicles), 1) if vehicles else None,
        "vehicle_rss_anon_mb_mean": round(statistics.mean(v.anon for v in vehicles), 1) if vehicles else None,
        "vehicle_rss_file_mb_mean": round(statistics.mean(v.file for v in vehicles), 1) if vehicles else None,
        "vehicle_rss_mb_max": round(max(v.rss for v in vehicles), 1) if vehicles else None,
        "vehicle_pss_mb_max": round(max(v.pss for v in vehicles), 1) if vehicles else None,
        "plant": per("plant"),
        "attacker": per("attacker"),
        "orchestrator": per("orchestrator"),
        "zygote": per("zygote"),
        "steps_cpu_share": steps_cpu,
        "cpu_s_per_step": cpu_per_step,
        "attacker_decisions_per_s": round(decisions / stepping_s, 1) if stepping_s > 0 else None,
        "status_payloads_per_vehicle_step": per_vehicle_step(metrics, "payloads", agents),
        "status_messages_per_vehicle_step": per_vehicle_step(metrics, "messages", agents),
        "solve_ms_p50": metrics.get("solve_ms_p50"),
        "solve_ms_p99": metrics.get("solve_ms_p99"),
        "load_before": round(load_before, 2),
        "load_after": round(os.getloadavg()[0], 2),
    }


def per_vehicle_step(metrics: dict[str, Any], what: str, agents: int) -> float | None:
    """The control plane's ``what`` (``payloads`` or ``messages``, ``status_traffic`` of
    ``metrics.json``) per vehicle and recorded step; None without them."""
    traffic, steps = metrics.get("status_traffic") or {}, metrics.get("steps")  # the steps recorded
    count = traffic.get(what)
    return round(count / (agents * steps), 2) if isinstance(count, int) and isinstance(steps, int) and steps > 0 else None


#: The realtime figures of a run's metrics.json a scaling row copies.
REALTIME_KEYS = ("deadline_misses", "deadline_loops", "clock_overruns", "budget_overruns", "tick_jitter_ms",
                 "realtime_degraded")


def growth_exponent(sizes: list[int], costs: list[float]) -> float | None:
    """The exponent b of the least-squares fit cost = a N^b on a log-log scale (None: fewer than 2 sizes)."""
    pairs = [(math.log(n), math.log(c)) for n, c in zip(sizes, costs, strict=True) if n > 0 and c and c > 0]
    if len(pairs) < 2 or len({x for x, _ in pairs}) < 2:
        return None
    mx = statistics.mean(x for x, _ in pairs)
    my = statistics.mean(y for _, y in pairs)
    return sum((x - mx) * (y - my) for x, y in pairs) / sum((x - mx) ** 2 for x, _ in pairs)


def print_table(rows: list[dict[str, Any]], title: str) -> None:
    """The lockstep rows as a table on stdout."""
    _table([r for r in rows if r.get("clock", "lockstep") == "lockstep"], title)
    rt = [r for r in rows if r.get("clock") == "realtime"]
    if rt:
        print(f"{'N':>4s} {'steps':>6s} {'missed':>7s} {'overruns':>9s} {'jitter p99 ms':>14s} {'ds_mean m':>10s} "
              f"{'degraded':>9s} {'status/veh-step':>15s}")
        for r in rt:
            p99 = (r.get("tick_jitter_ms") or {}).get("p99")
            print(f"{r['agents']:4d} {r['steps']:6d} {r.get('deadline_misses')!s:>7s} {r.get('clock_overruns')!s:>9s} "
                  f"{'-' if p99 is None else format(p99, '.1f'):>14s} {r.get('ds_mean_m') or float('nan'):10.4f} "
                  f"{r.get('realtime_degraded')!s:>9s} {_traffic(r):>15s}"
                  + ("" if r["complete"] else f"  INCOMPLETE: {r['error']}"))


def _traffic(row: dict[str, Any]) -> str:
    """``payloads/messages`` of the control plane per vehicle and step, or ``-``."""
    payloads, messages = row.get("status_payloads_per_vehicle_step"), row.get("status_messages_per_vehicle_step")
    return "-" if payloads is None or messages is None else f"{payloads:.2f}/{messages:.2f}"


def _table(rows: list[dict[str, Any]], title: str) -> None:
    print(title)
    print(f"{'N':>4s} {'start-up s':>10s} {'ready s':>8s} {'s/step':>7s} {'RSS/veh MB':>10s} {'anon+file':>11s} {'PSS/veh MB':>10s} "
          f"{'total RSS MB':>12s} {'total PSS MB':>12s} {'solve p50/p99 ms':>17s} {'CPU s/step':>10s} "
          f"{'atk dec/s':>9s} {'atk CPU':>7s} {'status/veh-step':>15s} {'load':>11s}")
    for r in rows:
        def f(v: Any, fmt: str) -> str:
            return "-" if v is None else format(v, fmt)
        solve = f"{f(r['solve_ms_p50'], '.1f')}/{f(r['solve_ms_p99'], '.1f')}"
        print(f"{r['agents']:4d} {f(r['startup_s'], '10.1f')} {f(r['ready_s'], '8.1f')} "
              f"{f(r['wall_per_step_s'], '7.3f')} {f(r['vehicle_rss_mb_mean'], '10.1f')} "
              f"{f(r.get('vehicle_rss_anon_mb_mean'), '5.1f')}+{f(r.get('vehicle_rss_file_mb_mean'), '5.1f')} "
              f"{f(r['vehicle_pss_mb_mean'], '10.1f')} {f(r['total_rss_mb'], '12.0f')} "
              f"{f(r['total_pss_mb'], '12.0f')} {solve:>17s} "
              f"{f((r.get('cpu_s_per_step') or {}).get('total'), '10.3f')} "
              f"{f(r.get('attacker_decisions_per_s'), '9.0f')} {f((r.get('steps_cpu_share') or {}).get('attacker'), '7.2f')} "
              f"{_traffic(r):>15s} {r['load_before']:5.2f}>{r['load_after']:5.2f}"
              + ("" if r["complete"] else f"  INCOMPLETE: {r['error']}"))


__all__ = ["REALTIME_KEYS", "Memory", "Sampler", "cpu_s", "growth_exponent", "measure", "memory_mb", "per_vehicle_step",
           "print_table", "scaling_scenario"]
