"""Solver paths behind the controllers' one interface: IPOPT (default), compiled IPOPT, SQP.

Every MPC builds its NLPs with `build_solver(name, nlp, ipopt_opts, settings, scaling)`
and calls the returned `NlpSolver` exactly like a CasADi ``nlpsol`` Function
(``solver(x0=..., p=..., lbx=..., ...)``, then ``solver.stats()``), with NumPy results: every
solver is called on NumPy buffers (`rrmpc.agents.numeric_call.NumericFunction`, the same
evaluation without CasADi's per-call conversions). `SolverSettings` chooses the path:

``"ipopt"`` (default) -- ``nlpsol(..., "ipopt")`` on the NLP as built, the SX virtual
machine evaluates the functions. With scaling off (the default for this path) the
returned object calls that Function with the caller's arguments unchanged, so results are
bit-identical to calling the nlpsol directly.

``"ipopt-compiled"`` -- the same IPOPT problem, but the NLP functions (f, g, their
gradient, Jacobian and Lagrangian Hessian) are generated as C by CasADi, compiled with
``gcc -O1 -shared -fPIC`` and loaded with ``nlpsol(name, "ipopt", "lib.so", opts)``. The
shared library is cached in ``$RRMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/rrmpc``, else
``~/.cache/rrmpc``, keyed by a SHA-256 of the serialized NLP Function, the options, the
compiler command and the CasADi version; written to a temporary file and renamed, so
concurrent processes may share the directory (the loser of a race compiles once more and
renames an identical file over it). A changed NLP (another horizon, weight, bound layout
inside g) has another key, so a stale library is never loaded.

A library that is not in the cache is compiled on first use (``compile_missing``, the
default), or, with ``compile_missing=False`` (the AUV scenarios' default), not compiled: the
solver runs on CasADi's own functions, the same iterations (``stats()["solver_path"]`` names
the uncompiled path); inside `collect_missing` the library is noted instead, which is how
``rrmpc solvers build`` learns what to compile ahead (`rrmpc.orchestrator.solver_build`). The generated C and CasADi's
virtual machine do the same IEEE operations in the same order (``-ffp-contract=off``: no
fused multiply-add either), so which of the two ran does not change a result.

``"sqp-compiled"`` -- the "sqp" path with its NLP functions (the Lagrangian's Hessian, the
Jacobians) compiled into a cached shared library as for "ipopt-compiled" (a library of its own:
the SQP method's functions, of the scaled NLP), loaded with ``nlpsol(name, "sqpmethod",
"lib.so", opts)``; the same iterations as "sqp" up to the compiler's floating point (bit for
bit on the AUV's closed loops measured). Its IPOPT fallback, and the NLPs it hands to IPOPT
(`SolverSettings.ipopt_equivalent`), load the IPOPT libraries "ipopt-compiled" loads.

``"sqp"`` -- ``nlpsol(..., "sqpmethod", {"qpsol": "qrqp" | "osqp" | "piqp"})`` with the exact
Hessian, on the scaled NLP, warm-started from the caller's primal/dual guess. If it does
not converge (``stats()["success"]`` false or a non-finite result), the IPOPT solver of the
same (unscaled) problem is called from the same warm start and its result is returned;
``stats()`` then has ``fallback=True``, ``solver_path="sqp->ipopt"`` and ``iter_count`` =
SQP + IPOPT iterations. The MPCs' soft (exact-penalty) NLPs are solved by IPOPT on the SQP
paths (`SolverSettings.ipopt_equivalent`): SQP did not converge on any of them measured.

Scaling is a change of variables, declared once per MPC from its physical ranges
(`Scaling`): w = D_x w_s, g_s = g / D_g. The objective is not scaled. Bounds, primal and
dual warm starts are mapped in and out by the wrapper, so callers always see the physical
problem. ``SolverSettings.scale`` None means the path's default: off for the two IPOPT
paths (IPOPT scales gradients itself; off keeps "ipopt" bit-identical and
"ipopt-compiled" identical to it up to the compiler's floating point), on for "sqp"
(unscaled, torques in newtons make the QPs badly conditioned and SQP fails often).

Determinism: no option of any path depends on wall-clock time.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np

from rrmpc.agents.numeric_call import NumericFunction
from rrmpc.scenario.common import QP_SOLVERS
from rrmpc.scenario.common import SOLVER_PATHS as PATHS

# the names of scenario.common's tuples, as types (a test holds them equal)
SolverPath = Literal["ipopt", "ipopt-compiled", "sqp", "sqp-compiled"]
QpSolver = Literal["qrqp", "osqp", "piqp"]

log = logging.getLogger(__name__)

# Libraries compiled by this process (a diagnostic; the cache test reads it in a subprocess).
compilations: list[Path] = []


@dataclass(frozen=True)
class SolverSettings:
    """How a controller's NLPs are solved. The defaults give today's IPOPT results bit for bit.

    Attributes
    ----------
    path : {"ipopt", "ipopt-compiled", "sqp", "sqp-compiled"}
        Solver path. "ipopt": CasADi's SX virtual machine evaluates the NLP functions for
        IPOPT. "ipopt-compiled": the same functions as C compiled into a cached shared
        library. "sqp": CasADi's ``sqpmethod`` with a sparse QP solver, IPOPT as fallback.
        "sqp-compiled": "sqp" with its functions compiled likewise.
    scale : bool or None
        Solve the scaled NLP (the MPC's declared `Scaling`). None: the path's default,
        False for "ipopt" and "ipopt-compiled", True for "sqp" and "sqp-compiled".
    qpsol : {"qrqp", "osqp", "piqp"}
        QP solver of the SQP paths: "qrqp" (CasADi's active-set, exact), "osqp" (ADMM) or
        "piqp" (a proximal interior point method: a fixed, small number of sparse
        factorizations a QP, where ADMM needs hundreds of iterations to 1e-8).
    sqp_max_iter : int
        SQP iterations before the path gives up and falls back to IPOPT.
    sqp_tol_pr : float
        SQP primal infeasibility tolerance (max constraint violation of the scaled NLP).
    sqp_tol_du : float
        SQP dual infeasibility tolerance (inf-norm of the Lagrangian gradient, scaled NLP).
    qp_tol : float
        Absolute and relative tolerance given to OSQP; PIQP's absolute tolerance, its relative
        one a tenth of it (PIQP's own ratio); unused by qrqp.
    fallback_to_ipopt : bool
        On an SQP failure, solve the same problem with IPOPT from the same warm start.
    rti_iterations : int
        Real-time mode of the "sqp" path (0: off, the exact solve). At most this many SQP
        iterations from the caller's warm start (the shifted previous solution); an iterate
        that is not converged is still accepted when it satisfies every constraint and bound
        to ``rti_tol_pr`` (``solver_path = "sqp-rti"``), else the exact SQP solve (at most
        ``sqp_max_iter`` iterations) of the same problem from the same warm start is returned
        (``stats()["rti_fallback"]``: the exact path's result bit for bit), and IPOPT's where
        that fails too.
    rti_tol_pr : float
        Largest constraint or bound violation (scaled NLP) of an accepted real-time iterate.
    compiler : str
        C compiler of the compiled paths (looked up on PATH).
    compiler_flags : tuple of str
        Flags added to ``-shared -fPIC``; part of the cache key.
    compile_missing : bool
        On a compiled path whose library is not in the cache: compile it now (True; about a
        minute for an AUV NLP on a small machine), or solve on CasADi's own functions with
        the same iterations (False; inside `collect_missing` the library is noted).
    """

    path: SolverPath = "ipopt"
    scale: bool | None = None
    qpsol: QpSolver = "qrqp"
    sqp_max_iter: int = 50
    sqp_tol_pr: float = 1.0e-8
    sqp_tol_du: float = 1.0e-8
    qp_tol: float = 1.0e-8
    fallback_to_ipopt: bool = True
    rti_iterations: int = 0
    rti_tol_pr: float = 1.0e-6
    compiler: str = "gcc"
    compiler_flags: tuple[str, ...] = ("-O1", "-ffp-contract=off")
    compile_missing: bool = True

    def __post_init__(self) -> None:
        if self.path not in PATHS:
            raise ValueError(f"solver path must be one of {', '.join(PATHS)}, got {self.path!r}")
        if self.qpsol not in QP_SOLVERS:
            raise ValueError(f"qpsol must be one of {', '.join(QP_SOLVERS)}, got {self.qpsol!r}")
        if self.sqp_max_iter < 1 or self.sqp_tol_pr <= 0 or self.sqp_tol_du <= 0 or self.qp_tol <= 0:
            raise ValueError("sqp_max_iter and the tolerances must be positive")
        if self.rti_iterations < 0 or self.rti_tol_pr <= 0:
            raise ValueError("rti_iterations must be >= 0 and rti_tol_pr positive")
        if self.rti_iterations and not self.sqp:
            raise ValueError(f"the real-time mode (rti_iterations > 0) needs the sqp path, not {self.path!r}")
        object.__setattr__(self, "compiler_flags", tuple(self.compiler_flags))

    def ipopt_equivalent(self) -> SolverSettings:
        """The IPOPT path of the same kind: "ipopt-compiled" for "sqp-compiled", "ipopt" for "sqp".

        What an SQP path hands an NLP it is not used for, and the path of its own IPOPT
        fallback: unscaled, no real-time mode, compiled where the SQP path is (so `rrmpc solvers
        build` compiles its library too, and ``compile_missing`` applies). The MPCs' soft
        (exact-penalty) NLPs go here: they relax the state and terminal constraints by slacks
        under an L1 penalty of weight 1e4, SQP's QP subproblems there are ill-conditioned, and
        SQP with OSQP or qrqp ended unconverged on every soft solve measured (AUV and vehicle,
        after which the IPOPT fallback solved it anyway), at 0.1-2 s a solve against a few ms
        for IPOPT.

        Returns
        -------
        SolverSettings
            These settings on the IPOPT paths.
        """
        if not self.sqp:
            return self
        path: SolverPath = "ipopt-compiled" if self.path == "sqp-compiled" else "ipopt"
        return dataclasses.replace(self, path=path, scale=False, rti_iterations=0)

    @property
    def sqp(self) -> bool:
        """Whether this is an SQP path ("sqp" or "sqp-compiled")."""
        return self.path in ("sqp", "sqp-compiled")

    @property
    def scaled(self) -> bool:
        """Whether the NLP is solved in scaled variables on this path."""
        return self.sqp if self.scale is None else bool(self.scale)


@dataclass(frozen=True)
class Scaling:
    """Change of variables w = x * w_s, g_s = g / g (elementwise; 1 where not declared).

    Attributes
    ----------
    x : numpy.ndarray
        Positive scale of every decision variable (physical unit per scaled unit, e.g. 1e3
        for a torque in kN).
    g : numpy.ndarray or None
        Positive scale of every constraint row; None: all ones.
    """

    x: np.ndarray
    g: np.ndarray | None = None

    @staticmethod
    def identity(n_x: int, n_g: int) -> Scaling:
        return Scaling(np.ones(n_x), np.ones(n_g))


def cache_dir() -> Path:
    """``$RRMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/rrmpc``, else ``~/.cache/rrmpc``."""
    env = os.environ.get("RRMPC_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "rrmpc"


def sqp_options(settings: SolverSettings) -> dict[str, Any]:
    """nlpsol options of the "sqp" path: quiet, exact Hessian, fixed iteration limits.

    ``min_step_size`` is 1e-14, not CasADi's 1e-10: near an optimum the QP solvers' multipliers
    lag the primal step, so a step of 1e-10 (scaled variables) can come while the dual
    infeasibility is still just above ``tol_du`` (1e-8). With 1e-10 sqpmethod then stops
    ("Search_Direction_Becomes_Too_Small") and the solve went to IPOPT: 3 of the 160 recorded
    vehicle instances on each QP solver; with 1e-14 the next one or two iterations converge.
    """
    if settings.qpsol == "qrqp":
        qp_opts: dict[str, Any] = {"print_iter": False, "print_header": False, "print_info": False,
                                   "error_on_fail": False}
    elif settings.qpsol == "piqp":
        qp_opts = {"piqp": {"verbose": False, "eps_abs": settings.qp_tol, "eps_rel": settings.qp_tol / 10},
                   "error_on_fail": False}
    else:
        # polish off: OSQP prints a line on every polish that finds no active set, even when quiet
        qp_opts = {"osqp": {"verbose": False, "eps_abs": settings.qp_tol, "eps_rel": settings.qp_tol,
                            "polish": False, "max_iter": 20000},
                   "warm_start_primal": True, "warm_start_dual": True, "error_on_fail": False}
    return {
        "qpsol": settings.qpsol,
        "qpsol_options": qp_opts,
        "max_iter": int(settings.rti_iterations or settings.sqp_max_iter),
        "tol_pr": float(settings.sqp_tol_pr),
        "tol_du": float(settings.sqp_tol_du),
        "min_step_size": 1e-14,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "print_time": False,
        "error_on_fail": False,
        "verbose_init": False,
        "show_eval_warnings": False,
    }


class NlpSolver:
    """A built NLP solver on one path; called like a CasADi nlpsol Function.

    ``solver(x0=, p=, lbx=, ubx=, lbg=, ubg=, lam_x0=, lam_g0=)`` returns a dict with
    "x", "f", "g", "lam_x", "lam_g" of the physical (unscaled) problem; ``stats()`` the
    stats of the last call with at least "return_status", "iter_count", "success", plus
    "solver_path" (which solver produced the result) and "fallback".
    """

    def __init__(self, name: str, nlp: dict, ipopt_opts: dict[str, Any], settings: SolverSettings,
                 scaling: Scaling | None = None) -> None:
        self.name = name
        self.settings = settings
        self.n_x = int(nlp["x"].numel())
        self.n_g = int(nlp["g"].numel())
        self.scaled = settings.scaled
        self.compiled = False  # True if this build compiled a library (cache miss)
        self.library: Path | None = None
        self.fallback_library: Path | None = None  # "sqp-compiled": the IPOPT library of its fallback
        self.solves = 0
        self.fallbacks = 0
        self._stats: dict[str, Any] = {}
        if scaling is None:
            scaling = Scaling.identity(self.n_x, self.n_g)
        self._dx = np.asarray(scaling.x, float).reshape(-1)
        self._dg = np.ones(self.n_g) if scaling.g is None else np.asarray(scaling.g, float).reshape(-1)
        if self._dx.shape != (self.n_x,) or self._dg.shape != (self.n_g,):
            raise ValueError(f"scaling must have {self.n_x} variable and {self.n_g} constraint entries")
        if np.any(~(self._dx > 0)) or np.any(~(self._dg > 0)):
            raise ValueError("scale factors must be positive")
        solved = _scaled_nlp(nlp, self._dx, self._dg) if self.scaled else nlp
        path = settings.path
        self._fallback: NumericFunction | None = None
        self._exact: NumericFunction | None = None  # the real-time mode's exact SQP solve
        if path in ("ipopt", "ipopt-compiled"):
            self.library = self._library(name, solved, ipopt_opts, "ipopt") if path == "ipopt-compiled" else None
            self._main = _nlpsol(name, "ipopt", self.library, solved, ipopt_opts)
        else:
            opts = sqp_options(settings)
            self.library = self._library(name, solved, opts, "sqpmethod") if path == "sqp-compiled" else None
            self._main = _nlpsol(name, "sqpmethod", self.library, solved, opts)
            if settings.rti_iterations:  # the exact solve a rejected real-time iterate hands over to
                self._exact = _nlpsol(name + "_exact", "sqpmethod", self.library, solved,
                                      sqp_options(dataclasses.replace(settings, rti_iterations=0)))
            if settings.fallback_to_ipopt:  # IPOPT on the unscaled NLP, compiled where this path is
                self.fallback_library = (self._library(name, nlp, ipopt_opts, "ipopt", settings.ipopt_equivalent())
                                         if path == "sqp-compiled" else None)
                self._fallback = _nlpsol(name + "_fallback", "ipopt", self.fallback_library, nlp, ipopt_opts)
        self._passthrough = not self.scaled and not settings.sqp
        #: The path that solves: the settings' path, or its uncompiled form when the library is missing.
        self.solver_path = path if self.library or not path.endswith("-compiled") else path.removesuffix("-compiled")

    def _library(self, name: str, nlp: dict, opts: dict[str, Any], plugin: str,
                 settings: SolverSettings | None = None) -> Path | None:
        """The cached library of `nlp` for `plugin`; compiled now, or None (noted as missing), when absent."""
        settings = settings or self.settings
        lib = library_path(name, nlp, opts, settings, plugin)
        if lib.is_file():
            return lib
        if settings.compile_missing:
            self.compiled = True
            return compile_library(lib, name, nlp, opts, settings, plugin)
        if _collecting is not None:
            _collecting.setdefault(lib, MissingLibrary(lib, name, nlp, opts, settings, plugin))
        elif lib not in _warned:
            _warned.add(lib)
            log.warning("the NLP %r is not compiled yet: it is solved on CasADi's own functions (the same "
                        "iterations, slower); `rrmpc solvers build` compiles it into %s", name, lib.parent)
        return None

    # ------------------------------------------------------------------ calls
    def __call__(self, **args: Any) -> dict[str, Any]:
        self.solves += 1
        if self._passthrough:
            sol = self._main(**args)
            st = self._main.stats()
            st.setdefault("solver_path", self.solver_path)
            st["fallback"] = False
            self._stats = st
            return sol
        scaled_args = self._scale_in(args)
        sol = self._main(**scaled_args)
        st = self._main.stats()
        out = self._scale_out(sol)
        ok = _converged(st, out)
        st["solver_path"] = self.solver_path
        st["fallback"] = False
        if not ok and self.settings.rti_iterations:
            if self._feasible(sol, scaled_args):
                ok = True  # a real-time iterate: not converged, but within every constraint
                st.update(success=True, solver_path="sqp-rti", rti_status=str(st.get("return_status", "unknown")),
                          return_status="Solved_To_Acceptable_Level")
            elif self._exact is not None:  # the exact SQP solve from the same start, as the exact path's
                rti_iters = int(st.get("iter_count", 0))
                sol = self._exact(**scaled_args)
                st = self._exact.stats()
                out = self._scale_out(sol)
                ok = _converged(st, out)
                st.update(solver_path=self.solver_path, fallback=False, rti_fallback=True,
                          iter_count=int(st.get("iter_count", 0)) + rti_iters)
        if not ok and self._fallback is not None:
            self.fallbacks += 1
            first_status, first_iters = str(st.get("return_status", "unknown")), int(st.get("iter_count", 0))
            out = self._fallback(**args)
            st = self._fallback.stats()
            st["iter_count"] = int(st.get("iter_count", 0)) + first_iters
            st["solver_path"] = "sqp->ipopt"
            st["fallback"] = True
            st["sqp_return_status"] = first_status
        self._stats = st
        return out

    def stats(self) -> dict[str, Any]:
        return self._stats

    def _feasible(self, sol: dict[str, Any], scaled_args: dict[str, Any]) -> bool:
        """Whether the scaled iterate `sol` violates no constraint or bound by more than rti_tol_pr."""
        x = np.asarray(sol["x"], float).reshape(-1)
        g = np.asarray(sol["g"], float).reshape(-1)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(g))):
            return False
        inf = np.inf
        viol = 0.0
        for v, lo_key, hi_key, n in ((x, "lbx", "ubx", self.n_x), (g, "lbg", "ubg", self.n_g)):
            lo = np.broadcast_to(scaled_args.get(lo_key, -inf), (n,))
            hi = np.broadcast_to(scaled_args.get(hi_key, inf), (n,))
            if n:
                viol = max(viol, float(np.max(np.maximum(lo - v, 0.0))), float(np.max(np.maximum(v - hi, 0.0))))
        return viol <= self.settings.rti_tol_pr

    # ------------------------------------------------------------------ scaling maps
    def _scale_in(self, args: dict[str, Any]) -> dict[str, Any]:
        """The arguments of the scaled NLP: bounds and primal guess divided by their scale, duals multiplied."""
        dx, dg = self._dx, self._dg
        out: dict[str, Any] = {}
        for key, val in args.items():
            if val is None:
                continue
            v = np.ravel(val)  # a scalar becomes one entry, broadcast against the scale below
            if key in ("x0", "lbx", "ubx"):
                v = v / dx
            elif key in ("lbg", "ubg"):
                v = v / dg
            elif key == "lam_x0":
                v = v * dx
            elif key == "lam_g0":
                v = v * dg
            out[key] = v
        return out

    def _scale_out(self, sol: dict[str, Any]) -> dict[str, Any]:
        dx, dg = self._dx, self._dg
        return {
            "x": np.asarray(sol["x"], float).reshape(-1) * dx,
            "f": float(sol["f"]),
            "g": np.asarray(sol["g"], float).reshape(-1) * dg,
            "lam_x": np.asarray(sol["lam_x"], float).reshape(-1) / dx,
            "lam_g": np.asarray(sol["lam_g"], float).reshape(-1) / dg,
            "lam_p": np.asarray(sol["lam_p"], float).reshape(-1),
        }


def _converged(stats: dict[str, Any], out: dict[str, Any]) -> bool:
    """Whether a solve succeeded by its own account and returned a finite primal."""
    return bool(stats.get("success", False)) and bool(np.all(np.isfinite(out["x"])))


def _nlpsol(name: str, plugin: str, library: Path | None, nlp: dict, opts: dict[str, Any]) -> NumericFunction:
    """`plugin`'s solver of `nlp` (from its compiled `library` where there is one) on NumPy buffers,
    failing as its options say (`NumericFunction`)."""
    solver = ca.nlpsol(name, plugin, str(library) if library else nlp, opts)
    return NumericFunction(solver, error_on_fail=bool(opts.get("error_on_fail", True)))


def build_solver(name: str, nlp: dict, ipopt_opts: dict[str, Any], settings: SolverSettings | None = None,
                 scaling: Scaling | None = None) -> NlpSolver:
    """The solver of `nlp` ({"x", "p", "f", "g"}, SX) on the path of `settings`.

    `ipopt_opts` are the nlpsol options of the IPOPT paths (and of the SQP fallback);
    `scaling` is used when ``settings.scaled`` (identity if None).
    """
    return NlpSolver(name, nlp, ipopt_opts, settings or SolverSettings(), scaling)


# ---------------------------------------------------------------------- scaling
def _scaled_nlp(nlp: dict, dx: np.ndarray, dg: np.ndarray) -> dict:
    """The NLP in w_s = w / dx with constraints g / dg (SX substitution, same sparsity)."""
    x, p = nlp["x"], nlp["p"]
    xs = ca.SX.sym("w_s", x.numel())
    fg = ca.Function("fg", [x, p], [nlp["f"], nlp["g"]])
    f, g = fg(ca.DM(dx) * xs, p)
    return {"x": xs, "p": p, "f": f, "g": g / ca.DM(dg)}


# ---------------------------------------------------------------------- compiled IPOPT
def cache_key(name: str, nlp: dict, opts: dict[str, Any], settings: SolverSettings, plugin: str = "ipopt") -> str:
    """SHA-256 (hex) of the serialized NLP, the plugin and its options, the compiler command and CasADi's version."""
    fn = ca.Function(name + "_nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
    h = hashlib.sha256()
    h.update(f"casadi {ca.__version__}\n".encode())  # type: ignore[attr-defined]
    if plugin != "ipopt":  # (the IPOPT libraries' keys stay what they were: caches remain valid)
        h.update(f"plugin {plugin}\n".encode())
    h.update(json.dumps({"compiler": settings.compiler, "flags": list(settings.compiler_flags)}).encode())
    h.update(json.dumps(opts, sort_keys=True, default=repr).encode())
    h.update(fn.serialize().encode())
    return h.hexdigest()


def library_path(name: str, nlp: dict, opts: dict[str, Any], settings: SolverSettings, plugin: str = "ipopt") -> Path:
    """Where the cache keeps the shared library of `nlp`'s functions for `plugin` (present or not)."""
    # The SQP method's functions (exact Hessian) depend on the NLP alone: its QP solver, limits and
    # tolerances are not in the code, so every SQP setting shares one library.
    key = cache_key(name, nlp, opts if plugin == "ipopt" else {}, settings, plugin)
    return cache_dir() / f"{name}{'' if plugin == 'ipopt' else '-' + plugin}-{key[:24]}.so"


@dataclass(frozen=True, eq=False)
class MissingLibrary:
    """A library a solver was built without (``compile_missing=False``): what `compile_library` needs."""

    path: Path
    name: str
    nlp: dict
    opts: dict[str, Any]
    settings: SolverSettings
    plugin: str

    def compile(self) -> Path:
        return compile_library(self.path, self.name, self.nlp, self.opts, self.settings, self.plugin)


# The libraries noted inside `collect_missing` (None outside: a run keeps no NLP for them), and
# those a solver was built without outside it, each warned about once.
_collecting: dict[Path, MissingLibrary] | None = None
_warned: set[Path] = set()


@contextlib.contextmanager
def collect_missing() -> Iterator[dict[Path, MissingLibrary]]:
    """Note, instead of warning about, every library a solver built inside is built without.

    Yields
    ------
    dict of Path to MissingLibrary
        The libraries noted so far, by cache path (filled while the block runs).
    """
    global _collecting
    outer, _collecting = _collecting, {}
    try:
        yield _collecting
    finally:
        _collecting = outer


def compile_library(lib: Path, name: str, nlp: dict, opts: dict[str, Any], settings: SolverSettings,
                    plugin: str = "ipopt") -> Path:
    """Generate `nlp`'s functions for `plugin` as C, compile them and put the library at `lib`.

    `lib` is the library's place in the cache (`library_path` of the same arguments). Written
    to a temporary file and renamed, so concurrent processes may share the cache.

    Returns
    -------
    Path
        `lib`.

    Raises
    ------
    RuntimeError
        No compiler on PATH, or the compiler failed (its last line in the message).
    """
    directory = lib.parent
    cc = shutil.which(settings.compiler)
    if cc is None:
        raise RuntimeError(f"solver path {settings.path!r} needs a C compiler: {settings.compiler!r} not found on PATH")
    directory.mkdir(parents=True, exist_ok=True)
    solver = ca.nlpsol(name, plugin, nlp, opts)
    # Said before the work: the AUV's NLPs take about a minute each on a small machine.
    log.warning("compiling the NLP %r to C once (cached in %s; later runs load it)", name, directory)
    with tempfile.TemporaryDirectory(prefix="rrmpc-cg-") as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {})
        cg.add(solver.oracle())
        for fname in solver.get_function():
            cg.add(solver.get_function(fname))
        cg.generate(tmp + os.sep)
        fd, tmp_lib = tempfile.mkstemp(prefix=f".{name}-", suffix=".so.tmp", dir=directory)
        os.close(fd)
        try:
            cmd = [cc, *settings.compiler_flags, "-shared", "-fPIC", os.path.join(tmp, f"{name}.c"), "-o", tmp_lib, "-lm"]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                last = (res.stderr.strip().splitlines() or ["no output"])[-1]
                raise RuntimeError(f"compiling the NLP of {name!r} failed ({settings.compiler}): {last}")
            os.replace(tmp_lib, lib)
        finally:
            if os.path.exists(tmp_lib):
                os.unlink(tmp_lib)
    compilations.append(lib)
    log.info("compiled %s", lib)
    return lib


__all__ = [
    "NlpSolver",
    "PATHS",
    "QP_SOLVERS",
    "Scaling",
    "SolverPath",
    "SolverSettings",
    "build_solver",
    "cache_dir",
    "cache_key",
    "MissingLibrary",
    "collect_missing",
    "compilations",
    "compile_library",
    "library_path",
    "sqp_options",
]
