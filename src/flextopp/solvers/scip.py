"""Stage 6d: spatial branch-and-bound with SCIP (PySCIPOpt) on the lifted program.

The model handed to SCIP is the transcription of :mod:`flextopp.transcription` written with
the state values (b, a1, a2, a3) at every evaluation point as variables of their own (linked
to the spline coefficients z by linear equalities) and boxed by
:func:`flextopp.solvers.relaxation.linear_boxes`; sigma = sqrt(b) with sigma^2 = b; every
constraint row as the quadratic expression of its canonical form (SCIP introduces one
auxiliary variable per product and builds McCormick envelopes on the boxes); the objective
through r_g >= b_g^(-1/2) at the Gauss points (convex, recognised by SCIP).  The local plan
is the starting incumbent.

SCIP's statuses map onto :class:`SolveOutcome`; the incumbent, the dual bound, the relative
gap (T - bound) / T, the node count and the time are returned.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any, Callable, TextIO

import numpy as np

from ..core.monomials import LINEAR, MONOMIALS, PRODUCTS
from ..errors import import_extra
from ..isolate import ChildDied, call_isolated
from ..progress import PLAIN_EVERY
from .base import SolveOutcome
from .lifted import LiftedProgram
from .relaxation import B_FLOOR, Boxes

__all__ = ["GlobalSolution", "solve_global", "solve_global_isolated", "IPOPT_OPTIONS"]

#: options file for the IPOPT inside SCIP (its NLP heuristics): MUMPS with AMD, not METIS
IPOPT_OPTIONS = "mumps_pivot_order 0\n"


@dataclass(frozen=True)
class GlobalSolution:
    outcome: SolveOutcome
    z: np.ndarray | None          #: incumbent spline coefficients (None if SCIP has none)
    objective: float              #: incumbent's objective in SCIP's model
    lower_bound: float            #: SCIP's dual bound on T
    gap: float                    #: (objective - lower_bound) / objective
    root_bound: float             #: dual bound at the end of the root node
    nodes: int
    seconds: float
    message: str
    start_accepted: bool | None = None   #: whether SCIP accepted z0 as its first incumbent


#: SCIP 10 (PySCIPOpt 6.3) aborted with heap corruption inside optimize() whenever a start
#: solution was handed to a model of this size or more (qb-2dof ED at N = 150: ~11 000
#: variables; never below ~4 000); beyond it only the objective limit carries the incumbent.
#: The abort was later traced to METIS in SCIP's IPOPT (:data:`IPOPT_OPTIONS`); with that
#: fix one 120 s run at N = 150 with the start did not abort: too little to lift the limit
MAX_VARS_WITH_START = 6000

#: SCIP gets at least this long, also when the plan's time limit is (nearly) used up
MIN_SCIP_SECONDS = 0.1
#: the child process is stopped this long after its deadline if SCIP has not returned
CHILD_GRACE = 2.0

_STATUS = {"optimal": SolveOutcome.OPTIMAL, "gaplimit": SolveOutcome.OPTIMAL,
           "infeasible": SolveOutcome.INFEASIBLE, "timelimit": SolveOutcome.TIME_LIMIT,
           "nodelimit": SolveOutcome.ITERATION_LIMIT, "totalnodelimit":
           SolveOutcome.ITERATION_LIMIT, "stallnodelimit": SolveOutcome.ITERATION_LIMIT,
           "memlimit": SolveOutcome.FAILURE, "userinterrupt": SolveOutcome.TIME_LIMIT}


def _linear(row, cols):
    quicksum = import_extra("pyscipopt", "global mode", "global").quicksum
    return quicksum(float(v) * cols[int(j)] for j, v in zip(row.indices, row.data))


def _progress_line(m, seconds: float, live: bool = True) -> str:
    """SCIP's state in one line (its objective: T by the grid's quadrature); rewritten in
    place on a terminal (``live``), a plain line elsewhere."""
    p, d = m.getPrimalbound(), m.getDualbound()
    gap = (p - d) / abs(p) if abs(p) < 1e19 else float("inf")
    text = (f"  global: {seconds:7.1f} s  incumbent {p:.6f} s  bound {d:.6f} s  "
            f"gap {100 * gap:8.3f} %  nodes {m.getNNodes()}   ")
    return f"\r{text}" if live else f"{text.rstrip()}\n"


def _is_terminal(stream: Any) -> bool:
    return bool(getattr(stream, "isatty", lambda: False)())


def _progress_handler(stream: TextIO | None, every: float, trace: list | None):
    _scip = import_extra("pyscipopt", "global mode", "global")
    SCIP_EVENTTYPE, Eventhdlr = _scip.SCIP_EVENTTYPE, _scip.Eventhdlr

    class Progress(Eventhdlr):  # type: ignore[misc,valid-type]
        """A live line: elapsed time, incumbent, bound, gap (at most every ``every`` s)."""

        def __init__(self) -> None:
            self.t0 = time.perf_counter()
            self.last = -np.inf
            # off a terminal (a log, a pipe): a plain line at most every PLAIN_EVERY s
            self.live = _is_terminal(stream)
            self.every = every if self.live else max(every, PLAIN_EVERY)

        def eventinit(self) -> None:
            self.model.catchEvent(SCIP_EVENTTYPE.NODESOLVED | SCIP_EVENTTYPE.BESTSOLFOUND,
                                  self)

        def eventexit(self) -> None:
            self.model.dropEvent(SCIP_EVENTTYPE.NODESOLVED | SCIP_EVENTTYPE.BESTSOLFOUND,
                                 self)

        def eventexec(self, event) -> dict:
            now = time.perf_counter() - self.t0
            if trace is not None:
                trace.append((now, self.model.getPrimalbound(), self.model.getDualbound()))
            if stream is not None and now - self.last >= self.every:
                self.last = now
                stream.write(_progress_line(self.model, now, self.live))
                stream.flush()
            return {}

    return Progress()


@dataclass
class _Model:
    """SCIP's model of the lifted program and handles to its variables."""

    m: Any                        #: pyscipopt.Model
    z: list[Any]                  #: spline coefficients
    X: list[list[Any]]            #: scaled states x~ (x = S x~) per state and point
    sig: list[Any]                #: sigma = sqrt(b) per point
    bg: list[Any]                 #: b at the Gauss points
    rg: list[Any]                 #: r_g >= b_g^(-1/2)
    T: Any                        #: the objective variable
    S: np.ndarray                 #: (4, E) scale of each state


def _fin(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _add_states(mod: _Model, prog: LiftedProgram, boxes: Boxes) -> None:
    """The states at every point, scaled by their boxes and linked to the coefficients;
    sigma with sigma^2 = b."""
    m, lo, hi, S = mod.m, boxes.lo, boxes.hi, mod.S
    for d in range(4):
        Md = prog.maps[d].tocsr()
        col = []
        for e in range(prog.E):
            lb = max(lo[d, e], B_FLOOR) if d == 0 else lo[d, e]
            v = m.addVar(f"x{d}_{e}", lb=_fin(lb / S[d, e]), ub=_fin(hi[d, e] / S[d, e]))
            m.addCons(v == _linear(Md[e] / S[d, e], mod.z), name=f"link{d}_{e}")
            col.append(v)
        mod.X.append(col)
    for e in range(prog.E):
        sv = m.addVar(f"sigma{e}", lb=float(np.sqrt(max(lo[0, e], B_FLOOR))),
                      ub=_fin(np.sqrt(hi[0, e])) if np.isfinite(hi[0, e]) else None)
        m.addCons(sv * sv == float(S[0, e]) * mod.X[0][e], name=f"sqrtb{e}")
        mod.sig.append(sv)


def _add_rows(mod: _Model, prog: LiftedProgram, quicksum: Callable[..., Any]) -> None:
    """Every constraint row as the quadratic expression of its canonical form."""
    m, X, S, sig = mod.m, mod.X, mod.S, mod.sig

    def term(c: np.ndarray, k: int, e: int) -> Any:
        """c_k times monomial k at point e, in the scaled states."""
        name = MONOMIALS[k]
        if name in PRODUCTS:
            i, j = PRODUCTS[name]
            return float(c[k]) * float(S[i, e] * S[j, e]) * (X[i][e] * X[j][e])
        d = LINEAR[name]
        return float(c[k]) * float(S[d, e]) * X[d][e]

    for row in prog.rows:
        C = row.coeffs
        for e in range(prog.E):
            for jn in range(C.shape[1]):
                c = C[e, jn]
                ks = [int(k) for k in np.flatnonzero(c != 0)]
                if not ks:
                    continue
                if row.sqrt_b and ks == [0]:
                    # sqrt(b) c0 in [lo, hi], and the same squared: linear in b, which
                    # the relaxation of sigma^2 = b alone does not give on a wide box
                    top = max(float(row.lower[e, jn]) ** 2, float(row.upper[e, jn]) ** 2)
                    m.addCons(float(c[0]) ** 2 * float(S[0, e]) * X[0][e] <= top,
                              name=f"{row.name}2_{e}_{jn}")
                    expr = float(c[0]) * sig[e]
                elif row.sqrt_b:
                    expr = sig[e] * quicksum((term(c, k, e) if k else float(c[0]))
                                             for k in ks)
                else:
                    expr = quicksum(term(c, k, e) for k in ks if k != 0)
                # the constant goes into the sides (PySCIPOpt drops the constant of a
                # nonlinear expression in a ranged constraint)
                const = float(c[0]) if (0 in ks and not row.sqrt_b) else 0.0
                lo_r, hi_r = float(row.lower[e, jn]) - const, float(row.upper[e, jn]) - const
                if np.isfinite(lo_r) and np.isfinite(hi_r):
                    m.addCons((lo_r <= expr) <= hi_r, name=f"{row.name}_{e}_{jn}")
                elif np.isfinite(hi_r):
                    m.addCons(expr <= hi_r, name=f"{row.name}_{e}_{jn}")
                elif np.isfinite(lo_r):
                    m.addCons(expr >= lo_r, name=f"{row.name}_{e}_{jn}")


def _add_objective(mod: _Model, prog: LiftedProgram, quicksum: Callable[..., Any]) -> None:
    """T = sum_g w_g r_g with r_g >= b_g^(-1/2) at the Gauss points (convex)."""
    m = mod.m
    Gm = prog.gauss_map.tocsr()
    w = prog.gauss_weights
    for g in range(Gm.shape[0]):
        b = m.addVar(f"bg{g}", lb=B_FLOOR, ub=None)
        m.addCons(b == _linear(Gm[g], mod.z), name=f"gauss{g}")
        r = m.addVar(f"r{g}", lb=0.0, ub=None)
        m.addCons(r >= b ** (-0.5), name=f"obj{g}")
        mod.bg.append(b)
        mod.rg.append(r)
    mod.T = m.addVar("T", lb=0.0, ub=None)
    m.addCons(mod.T == quicksum(float(w[g]) * mod.rg[g] for g in range(len(mod.rg))),
              name="duration")
    m.setObjective(mod.T, "minimize")


def _build_model(prog: LiftedProgram, boxes: Boxes) -> _Model:
    """SCIP's model of ``prog`` within ``boxes``."""
    _scip = import_extra("pyscipopt", "global mode", "global")
    m = _scip.Model("flextopp_global")
    m.hideOutput(True)
    lo, hi = boxes.lo, boxes.hi
    # every state variable scaled by its box (x = S x~, |x~| <= 1): the products of the
    # end states (a3 ~ 1e4 with coefficients ~ 1e-8) otherwise leave SCIP's LPs so badly
    # conditioned that it prunes feasible regions (a wrong "optimal" was observed)
    S = np.where(np.isfinite(lo) & np.isfinite(hi), np.maximum(np.abs(lo), np.abs(hi)), 1.0)
    S = np.where(S > 0, S, 1.0)
    z = [m.addVar(f"c{i}", lb=None, ub=None) for i in range(prog.n_vars)]
    mod = _Model(m=m, z=z, X=[], sig=[], bg=[], rg=[], T=None, S=S)
    _add_states(mod, prog, boxes)
    _add_rows(mod, prog, _scip.quicksum)
    _add_objective(mod, prog, _scip.quicksum)
    return mod


def _set_start(mod: _Model, prog: LiftedProgram, z0: np.ndarray) -> tuple[float, bool | None]:
    """The local optimum's T as objective limit (SCIP prunes every node whose bound reaches
    it, as it would with the incumbent itself) and, on models below MAX_VARS_WITH_START,
    the local optimum as a start solution.  Returns T0 and whether SCIP accepted the start."""
    m, S = mod.m, mod.S
    c0 = prog.coefficients(z0)
    st0 = [Md @ c0 for Md in prog.maps]
    b0 = prog.gauss_map @ c0
    T0 = float(np.sum(prog.gauss_weights / np.sqrt(b0)))
    m.setObjlimit(T0 * (1 + 1e-9))
    if m.getNVars() > MAX_VARS_WITH_START:
        return T0, None
    sol = m.createSol()
    for i, v in enumerate(mod.z):
        m.setSolVal(sol, v, float(c0[i]))
    for d in range(4):
        for e in range(prog.E):
            m.setSolVal(sol, mod.X[d][e], float(st0[d][e] / S[d, e]))
    for e in range(prog.E):
        m.setSolVal(sol, mod.sig[e], float(np.sqrt(max(st0[0][e], 0.0))))
    for g in range(len(mod.bg)):
        m.setSolVal(sol, mod.bg[g], float(b0[g]))
        m.setSolVal(sol, mod.rg[g], float(b0[g] ** -0.5))
    m.setSolVal(sol, mod.T, T0)
    # stored as a candidate: SCIP checks it when solving starts and drops it if it is
    # infeasible to its tolerances
    return T0, bool(m.addSol(sol, free=True))


def _run(mod: _Model, *, time_limit: float, gap: float, node_limit: int, stream: Any,
         every: float, scip_params: dict | None, on_model: Callable | None,
         trace: list | None, deadline: float | None = None) -> float:
    """Set the limits and options, optimise; returns the seconds spent in SCIP.
    ``deadline``: a ``time.time()`` at which SCIP must have stopped (the plan's time limit
    less what comes after SCIP), whatever ``time_limit`` says."""
    m = mod.m
    if deadline is not None:
        time_limit = min(time_limit, max(MIN_SCIP_SECONDS, deadline - time.time()))
    m.setParam("limits/time", float(time_limit))
    m.setParam("limits/gap", float(gap))
    if node_limit > 0:
        m.setParam("limits/nodes", int(node_limit))
    # SCIP's NLP heuristics call its own IPOPT, whose MUMPS orders with METIS by default;
    # on the N = 150 models that aborted the process with heap corruption
    # ("munmap_chunk(): invalid pointer", 11-51 s into the solve), the failure reported
    # upstream for METIS inside SCIP's NLP heuristics.  AMD ordering avoids that code path.
    # Set before ``scip_params``, so that a caller's own options file wins.
    fd, optfile = tempfile.mkstemp(prefix="flextopp_scip_ipopt_", suffix=".opt")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(IPOPT_OPTIONS)
        m.setParam("nlpi/ipopt/optfile", optfile)
        for k, v in (scip_params or {}).items():
            m.setParam(k, v)
        if stream is not None or trace is not None:
            m.includeEventhdlr(_progress_handler(stream, every, trace), "flextopp_progress",
                               "live progress line")
        if on_model is not None:
            on_model(m)
        t0 = time.perf_counter()
        m.optimize()
    finally:
        os.unlink(optfile)
    secs = time.perf_counter() - t0
    if stream is not None:
        live = _is_terminal(stream)
        stream.write(f"{_progress_line(m, secs, live).rstrip()} ({m.getStatus()})\n")
        stream.flush()
    return secs


def _result(mod: _Model, prog: LiftedProgram, secs: float, T0: float | None,
            accepted: bool | None) -> GlobalSolution:
    """SCIP's status, incumbent and bounds as a :class:`GlobalSolution`."""
    m = mod.m
    status = m.getStatus()
    if status == "infeasible" and T0 is not None:
        # under the objective limit this says: no point better than the local optimum
        return GlobalSolution(outcome=SolveOutcome.OPTIMAL, z=None, objective=T0,
                              lower_bound=T0, gap=0.0, root_bound=float(m.getDualboundRoot()),
                              nodes=int(m.getNNodes()), seconds=secs,
                              message="SCIP: no point better than the local optimum",
                              start_accepted=accepted)
    best = m.getBestSol() if m.getNSols() > 0 else None
    zb = None if best is None else prog.z(np.array([m.getSolVal(best, v) for v in mod.z]))
    p, d = m.getPrimalbound(), m.getDualbound()
    rel_gap = (p - d) / abs(p) if best is not None and abs(p) < m.infinity() else float("inf")
    return GlobalSolution(outcome=_STATUS.get(status, SolveOutcome.FAILURE), z=zb,
                          objective=float(p), lower_bound=float(d), gap=float(rel_gap),
                          root_bound=float(m.getDualboundRoot()), nodes=int(m.getNNodes()),
                          seconds=secs, message=f"SCIP: {status}", start_accepted=accepted)


def solve_global(prog: LiftedProgram, boxes: Boxes, z0: np.ndarray | None, *,
                 time_limit: float = 60.0, gap: float = 1e-3, node_limit: int = -1,
                 progress: bool | TextIO = False, every: float = 1.0,
                 scip_params: dict | None = None,
                 on_model: Callable | None = None,
                 trace: list | None = None, deadline: float | None = None) -> GlobalSolution:
    """Branch-and-bound on ``prog`` within ``boxes`` (see the module docstring).

    ``z0`` (the local solution) becomes SCIP's first incumbent; ``gap`` is the relative gap
    at which SCIP stops; ``node_limit = 1`` stops after the root node.  ``trace`` (a list)
    receives (seconds, incumbent, bound) at every solved node and new incumbent.
    ``deadline``: a ``time.time()`` by which SCIP stops (see :func:`_run`).
    """
    mod = _build_model(prog, boxes)
    T0, accepted = _set_start(mod, prog, z0) if z0 is not None else (None, None)
    stream: Any = (progress if hasattr(progress, "write") else sys.stderr) if progress \
        else None
    secs = _run(mod, time_limit=time_limit, gap=gap, node_limit=node_limit, stream=stream,
                every=every, scip_params=scip_params, on_model=on_model, trace=trace,
                deadline=deadline)
    return _result(mod, prog, secs, T0, accepted)


def solve_in_child(task: tuple[tuple[Any, ...], dict[str, Any]]) -> GlobalSolution:  # pragma: no cover
    """What the child of :func:`solve_global_isolated` runs: ``solve_global(*args,
    **kwargs)``."""
    args, kwargs = task
    return solve_global(*args, **kwargs)


def solve_global_isolated(prog: LiftedProgram, boxes: Boxes, z0: np.ndarray | None,
                          **kwargs: Any) -> GlobalSolution:
    """:func:`solve_global` in a child process.

    SCIP 10 (PySCIPOpt 6.3) was seen to abort with heap corruption inside ``optimize()`` on
    the panda-sized and N = 150 models, before its IPOPT was given :data:`IPOPT_OPTIONS`;
    in a child process any such crash becomes a ``FAILURE`` outcome instead of killing the
    caller.  The child is a fresh interpreter started on this module alone (not fork, which
    would copy the parent's threads and locks, e.g. of a BLAS pool or a Dask worker; not
    multiprocessing's spawn, which re-imports the caller's main script and so fails in a
    script without a ``__main__`` guard; :class:`flextopp.isolate.Isolated`); arguments
    and result go through its pipes, the child's stderr (the progress line) is the
    caller's."""
    t0 = time.perf_counter()
    deadline = kwargs.get("deadline")
    # past its deadline (and a grace for writing its result) the child is stopped
    timeout = None if deadline is None else max(0.0, deadline - time.time()) + CHILD_GRACE
    result: object = None
    try:
        result = call_isolated("flextopp.solvers.scip:solve_in_child",
                               ((prog, boxes, z0), kwargs), timeout)
        code_text, outcome = "no result", SolveOutcome.FAILURE
    except TimeoutError:
        code_text = f"stopped {CHILD_GRACE:g} s after the time limit"
        outcome = SolveOutcome.TIME_LIMIT
    except ChildDied as exc:
        code_text, outcome = exc.how, SolveOutcome.FAILURE
    except ChildProcessError as exc:
        code_text, outcome = str(exc), SolveOutcome.FAILURE
    if isinstance(result, GlobalSolution):
        return result
    return GlobalSolution(outcome=outcome, z=None, objective=float("nan"),
                          lower_bound=float("-inf"), gap=float("inf"),
                          root_bound=float("-inf"), nodes=0,
                          seconds=time.perf_counter() - t0,
                          message=f"SCIP process ended without a result ({code_text})")
