"""Each layer alone: the monomial table, the grid and spline, the solvers' outcome mapping,
the bounded cache, the import layering (no cycle, no private name imported across modules)
and what ``import flextopp`` loads."""

import ast
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import flextopp as ft
from flextopp.core.monomials import FACTORS, INDEX, LINEAR, MONOMIALS, PRODUCTS, STATES, \
    monomial_values
from flextopp.result import Status
from flextopp.solvers.base import SolveOutcome
from flextopp.transcription.quartic import Grid, PiecewiseQuartic, quartic_basis, state_maps

SRC = Path(__file__).resolve().parents[1] / "src" / "flextopp"


def test_monomial_evaluator_matches_the_names():
    # independent reference: each name evaluated as a Python expression in the states
    rng = np.random.default_rng(0)
    st = rng.normal(size=(4, 7))
    env = dict(zip(STATES, st))
    vals = monomial_values(list(st), np.ones(7))
    assert len(vals) == len(MONOMIALS) == len(FACTORS)
    for name, v in zip(MONOMIALS, vals):
        ref = np.ones(7) if name == "1" else eval(name, {}, env)  # noqa: S307 - test only
        np.testing.assert_array_equal(v, ref)          # the same products: exact
    assert set(LINEAR) | set(PRODUCTS) | {"1"} == set(MONOMIALS)
    assert all(MONOMIALS[INDEX[k]] == k for k in MONOMIALS)


def test_monomial_evaluator_works_on_casadi_expressions():
    ca = pytest.importorskip("casadi")
    x = ca.SX.sym("x", 4)
    f = ca.Function("f", [x], [ca.vertcat(*monomial_values([x[i] for i in range(4)],
                                                          ca.SX(1)))])
    p = np.array([0.3, -1.2, 2.0, 0.7])
    np.testing.assert_allclose(np.asarray(f(p)).ravel(),
                               np.stack(monomial_values(list(p), 1.0)), rtol=1e-15)


def test_state_maps_reproduce_a_global_quartic_and_its_derivatives():
    # b(u) = a global quartic is a C^3 piecewise quartic: node states are its derivatives,
    # w its (constant) fourth derivative; the maps must reproduce it anywhere (round-off)
    # a non-uniform grid (interval ratios up to ~3; the basis' a3 columns scale like h^-3)
    g = Grid(np.linspace(0, 1, 11) + np.r_[0, np.random.default_rng(1).uniform(-0.04, 0.04, 9), 0])
    P = np.polynomial.Polynomial([1.0, -0.5, 2.0, 0.3, -1.1])
    z = np.concatenate([P.deriv(d)(g.u) if d else P(g.u) for d in range(4)]
                       + [np.full(g.N, P.deriv(4)(0.0))])
    u = np.linspace(0, 1, 57)
    for d, E in enumerate(state_maps(g, u)):
        np.testing.assert_allclose(E @ z, P.deriv(d)(u) if d else P(u), atol=1e-12)
    # the direct evaluation of a PiecewiseQuartic (no matrix) too
    for d, v in enumerate(PiecewiseQuartic(g, z).states(u)):
        np.testing.assert_allclose(v, P.deriv(d)(u) if d else P(u), atol=1e-12)
    # the B-spline basis spans it: least squares recovers z exactly
    Z = quartic_basis(g).toarray()
    c = np.linalg.lstsq(Z, z, rcond=None)[0]
    # round-off of a least-squares solve whose rows (a3, w) carry h^-3, h^-4 ~ 1e4 here
    np.testing.assert_allclose(Z @ c, z, atol=1e-11)
    # and the duration of a constant b = k is 1 / sqrt(k) (closed form)
    zc = np.zeros(g.n_z)
    zc[: g.N + 1] = 4.0
    # (a 16-point Gauss rule integrates the constant 1/sqrt(4) exactly: round-off only)
    assert PiecewiseQuartic(g, zc).duration == pytest.approx(0.5, rel=1e-14)


def test_gauss_rule_integrates_quartics_exactly():
    g = Grid.uniform(7)
    u, w = g.gauss()
    # 4 points are exact up to degree 7: round-off of 28 terms only
    assert np.sum(w * u ** 4) == pytest.approx(1 / 5, rel=1e-14)


def test_every_solver_outcome_maps_to_a_plan_status():
    from flextopp.planner import _OUTCOME_STATUS
    from flextopp.solvers.ipopt import IPOPT_OUTCOMES
    assert set(_OUTCOME_STATUS) == set(SolveOutcome)
    assert set(_OUTCOME_STATUS.values()) <= set(Status)
    assert IPOPT_OUTCOMES["Infeasible_Problem_Detected"] is SolveOutcome.INFEASIBLE
    assert IPOPT_OUTCOMES["Maximum_Iterations_Exceeded"] is SolveOutcome.ITERATION_LIMIT


#: each layer and the layers it may import (the pipeline order of the README)
LAYERS = ["errors", "progress", "cache", "isolate", "options", "model", "path", "core", "transcription",
          "solvers", "result", "trajectory", "verify", "diagnosis", "certify", "planner", "preset", "replanning", "segments", "simulation",
          "cases", "io", "parametrize", "app"]


def _layer(module: str) -> str:
    return module.split(".")[0]


@pytest.mark.parametrize("file", sorted(p for p in SRC.rglob("*.py")
                                        if p.name not in ("__init__.py", "__main__.py")),
                         ids=lambda p: str(p.relative_to(SRC)))
def test_modules_import_only_layers_below(file):
    rel = file.relative_to(SRC).with_suffix("")
    me = _layer(".".join(rel.parts))
    pkg = rel.parts[:-1]
    tree = ast.parse(file.read_text())
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom) or node.level == 0:
            continue
        base = list(pkg[: len(pkg) - (node.level - 1)]) if node.level > 1 else list(pkg)
        target = ".".join(base + ([node.module] if node.module else []))
        other = _layer(target) if target else me
        if other == me:
            continue
        # module-level imports must point down; imports inside a function (lazy, for a
        # convenience method of the data classes) may point up
        top_level = node in tree.body or any(node in getattr(n, "body", []) for n in tree.body
                                             if isinstance(n, ast.If))
        if top_level:
            assert LAYERS.index(other) < LAYERS.index(me), \
                f"{rel}: {me} imports {target} ({other} is not below {me})"


# ------------------------------------------------------------------ import graph of a package
def _modules(root: Path) -> dict[str, Path]:
    """Every module below the package folder ``root`` by its dotted name (a package by its
    folder's, e.g. ``flextopp.transcription``)."""
    out = {}
    for f in sorted(root.rglob("*.py")):
        parts = (root.name, *f.relative_to(root).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _module_level(tree: ast.Module) -> set[ast.stmt]:
    """The statements that run on import: the module's own and those of its top-level
    ``if`` (``TYPE_CHECKING`` too) and ``try`` blocks; not those inside a function."""
    out: set[ast.stmt] = set()
    for n in tree.body:
        out.add(n)
        if isinstance(n, (ast.If, ast.Try)):
            out.update(n.body, n.orelse, *(h.body for h in getattr(n, "handlers", [])))
    return out


def _package_imports(root: Path) -> Iterator[tuple[str, str, str, bool, bool]]:
    """(importer, imported module, imported name, module-level?, the name is that module?)
    of every ``from ... import`` in the modules below ``root`` that names a module of the
    same package: ``from .x import n`` gives the module ``x``, or ``x.n`` when that is a
    module itself."""
    mods = _modules(root)
    for me, file in mods.items():
        here = me.split(".") if file.name == "__init__.py" else me.split(".")[:-1]
        tree = ast.parse(file.read_text())
        top = _module_level(tree)
        for node in ast.walk(tree):
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level:
                up = here[: len(here) - node.level + 1]
                target = ".".join(up + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target not in mods:
                continue                              # another distribution's module
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                yield me, sub if sub in mods else target, alias.name, node in top, sub in mods


def import_cycles(root: Path) -> list[list[str]]:
    """The strongly connected components of more than one module in the graph of the
    module-level imports below ``root`` (Tarjan's algorithm): each is an import cycle."""
    graph: dict[str, set[str]] = {m: set() for m in _modules(root)}
    for me, target, _, top, _ in _package_imports(root):
        if top and target != me:
            graph[me].add(target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = stack[stack.index(v):]
            del stack[stack.index(v):]
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return cycles


def private_imports(root: Path) -> list[str]:
    """Every private name (a leading ``_``, not a dunder) one module below ``root`` imports
    from another, at any depth (a function's lazy import too).  A private submodule is
    private to its package: the modules inside that package may import it."""
    found = []
    for me, target, name, _, is_module in _package_imports(root):
        private = name.startswith("_") and not (name.startswith("__") and name.endswith("__"))
        package = target.rpartition(".")[0]
        inside = is_module and (me == package or me.startswith(f"{package}."))
        if private and not inside:
            found.append(f"{me} imports {name} from {target}")
    return found


def test_no_import_cycle_inside_a_layer():
    # across layers the module-level imports point down (above): a cycle is inside a layer
    assert import_cycles(SRC) == []


def test_no_private_name_is_imported_from_another_module():
    assert private_imports(SRC) == []


def test_the_import_checks_catch_a_mutant_package(tmp_path):
    # a package with what the checks forbid (the mutant): a cycle a <-> b (one side under
    # TYPE_CHECKING), a private name of another module, a private submodule imported from
    # outside its package; and what they allow: a dunder name, a private submodule imported
    # inside its package, a lazy import inside a function that would close a cycle
    pkg = tmp_path / "mutant"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "from .a import f\n",
        "a.py": "from __future__ import annotations\nfrom .b import g, _helper\n"
                "def f():\n    from .c import h\n    return h\n",
        "b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import f\n"
                "from . import _kernels\ndef g(): pass\ndef _helper(): pass\n",
        "_kernels.py": "__all__ = []\n",
        "c.py": "from .a import f\nfrom .sub.d import __version__\nfrom .sub import _impl\n"
                "def h(): pass\n",
        "sub/__init__.py": "",
        "sub/_impl.py": "",
        "sub/d.py": "from .. import _kernels\nfrom . import _impl\n__version__ = '1'\n",
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    assert import_cycles(pkg) == [["mutant.a", "mutant.b"]]
    assert private_imports(pkg) == ["mutant.a imports _helper from mutant.b",
                                    "mutant.c imports _impl from mutant.sub._impl"]
    # without the cycle and the private import the checks pass
    (pkg / "b.py").write_text("from . import _kernels\ndef g(): pass\n")
    (pkg / "a.py").write_text("from .b import g\ndef f():\n    from .c import h\n    return h\n")
    (pkg / "c.py").write_text("from .a import f\nfrom .sub.d import __version__\n"
                              "def h(): pass\n")
    assert import_cycles(pkg) == [] and private_imports(pkg) == []


def test_import_flextopp_loads_no_heavy_dependency():
    code = ("import sys, flextopp; heavy = [m for m in ('casadi', 'pinocchio', 'matplotlib', "
            "'pyscipopt', 'highspy', 'numba') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_a_plan_on_a_straight_path_does_not_import_scipy_interpolate():
    # the command line's start: scipy.interpolate (and scipy.optimize behind it) cost
    # ~0.4 s to import; the banded solver's B-spline maps are flextopp's own
    code = ("import sys, flextopp as ft; c = ft.load_case('qb-2dof'); "
            "p = ft.plan(c.robot, c.path, c.bounds, 'ed', options=ft.PlanOptions(grid=20)); "
            "print(p.ok, 'scipy.interpolate' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "True False"


def test_the_command_line_loads_the_case_schema_for_case_files_only(tmp_path):
    # pydantic (the case-file schema, ~0.2 s to import) for a case file, not for --robot
    code = ("import sys; from flextopp.app.cli import main; "
            "rc = main(sys.argv[1:] + ['--grid', '20']); "
            "print(rc, 'pydantic' in sys.modules)")
    f = tmp_path / "c.toml"
    f.write_text('[robot]\nbuiltin = "qb-2dof"\n')
    for argv, loaded in ((["plan", "--robot", "qb-2dof"], "False"), (["plan", str(f)], "True")):
        out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True,
                             text=True, check=True).stdout.strip().splitlines()[-1]
        assert out == f"0 {loaded}", argv


def test_spline_bands_are_the_sparse_products_to_the_last_bit():
    # the bands against the sparse computation they replace (SciPy's products of the
    # design matrix and the coefficient-difference matrices, the derivative recurrence):
    # the same sums in the same order, so equal to the last bit, on a non-uniform grid with
    # points at every knot and both ends
    import scipy.sparse as sps

    from flextopp.transcription.quartic import design_matrix, spline_maps
    rng = np.random.default_rng(7)
    u = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 23)]))
    x = np.concatenate([rng.uniform(0, 1, 400), u])
    t = np.concatenate([[0.0] * 4, u, [1.0] * 4])
    D = sps.identity(t.size - 5, format="csr")
    tt, kk = t, 4
    for d, M in enumerate(spline_maps(u, x, 4)):
        if d > 0:
            m = tt.size - kk - 1
            f = kk / (tt[kk + 1: kk + m] - tt[1: m])
            D = (sps.diags([-f, f], [0, 1], shape=(m - 1, m), format="csr") @ D).tocsr()
            tt, kk = tt[1:-1], kk - 1
        ref = sps.csr_matrix(design_matrix(x, tt, kk) @ D).toarray()
        np.testing.assert_array_equal(M.toarray(), ref)


def test_spline_fit_is_the_dense_least_squares():
    # the banded normal equations of fit_spline against NumPy's dense least squares (SVD)
    # of the same design matrix, on random non-uniform grids with noisy values at 8 Gauss
    # points an interval (a re-plan's fit): 1e-12 of the largest coefficient, because the
    # normal equations square the basis' condition number (measured <= 5.6e-14)
    from flextopp.transcription.quartic import Grid, fit_spline, spline_maps
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(5, 300))
        u = np.unique(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, n - 1)]))
        x = Grid(u).gauss(8)[0]
        y = np.cos(3 * x) + 2 + rng.normal(0, 1e-3, x.size)
        ref = np.linalg.lstsq(spline_maps(u, x, 0)[0].toarray(), y, rcond=None)[0]
        np.testing.assert_allclose(fit_spline(u, x, y), ref, rtol=0,
                                   atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_b_spline_design_matrix_is_scipys(k):
    # flextopp's de Boor design matrix against SciPy's BSpline.design_matrix (the
    # independent implementation), clamped knots with an interior repeated knot, points at
    # every knot and at both ends: the same to the last bit (the same recurrence in the same
    # order, so that the banded solver's plans are bit-identical to those built on SciPy's);
    # and the quartic maps' derivatives against BSpline's own derivatives (round-off of the
    # differentiation recurrence: 1e-15 of the largest entry, times 10)
    from scipy.interpolate import BSpline

    from flextopp.transcription.quartic import design_matrix, spline_maps
    rng = np.random.default_rng(k)
    inner = np.sort(rng.uniform(0, 1, 9))
    u = np.sort(np.concatenate([[0.0], inner, [inner[4]], [1.0]]))
    t = np.concatenate([[0.0] * k, u, [1.0] * k])
    x = np.concatenate([rng.uniform(0, 1, 300), u])
    np.testing.assert_array_equal(design_matrix(x, t, k).toarray(),
                                  BSpline.design_matrix(x, t, k).toarray())
    if k == 4:
        g = np.unique(u)
        t4 = np.concatenate([[0.0] * 4, g, [1.0] * 4])
        basis = BSpline(t4, np.eye(t4.size - 5), 4)
        for d, M in enumerate(spline_maps(g, x, 4)):
            ref = basis(x, nu=d)
            np.testing.assert_allclose(M.toarray(), ref, rtol=0,
                                       atol=1e-15 * np.abs(ref).max() * 10)


def test_mccormick_rows_hold_for_the_product_and_are_tight_at_the_corners():
    # the envelope of w = x y on a box (relaxation builder alone, no LP): every (x, y, x y)
    # of the box satisfies its rows (validity), and at a corner the two lower (or upper)
    # rows meet the product exactly (McCormick's envelopes are exact at the corners)
    import scipy.sparse as sp
    from flextopp.solvers.relaxation import _Builder, _mccormick
    rng = np.random.default_rng(3)
    k = 5
    xl, yl = rng.uniform(-2, 0, k), rng.uniform(-1, 1, k)
    xu, yu = xl + rng.uniform(0.1, 2, k), yl + rng.uniform(0.1, 2, k)
    bld = _Builder(3 * k)                     # columns: x (k), y (k), w (k)
    I = sp.identity(k, format="csr")
    Z = sp.csr_matrix((k, k))
    X, Y, W = (sp.hstack(b).tocsr() for b in ([I, Z, Z], [Z, I, Z], [Z, Z, I]))
    _mccormick(bld, W, X, Y, xl, xu, yl, yu)
    A, lo, hi = bld.matrix(), np.concatenate(bld.lo), np.concatenate(bld.hi)
    for _ in range(50):
        x, y = rng.uniform(xl, xu), rng.uniform(yl, yu)
        r = A @ np.concatenate([x, y, x * y])
        assert np.all(r >= lo - 1e-12) and np.all(r <= hi + 1e-12)   # round-off only
    for x, y in ((xl, yl), (xu, yu), (xl, yu), (xu, yl)):
        r = A @ np.concatenate([x, y, x * y])
        tight = np.isclose(r, lo, atol=1e-12) | np.isclose(r, hi, atol=1e-12)
        assert tight.reshape(4, k).sum(axis=0).min() >= 2
    # a w below the lower envelope at an interior point violates a row
    x, y = 0.5 * (xl + xu), 0.5 * (yl + yu)
    lower = np.maximum(yl * x + xl * y - xl * yl, yu * x + xu * y - xu * yu)
    r = A @ np.concatenate([x, y, lower - 1e-3])
    assert np.any(r < lo - 1e-6)


def test_product_box_is_the_interval_product():
    from flextopp.solvers.relaxation import _product_box
    lo = np.array([[-2.0, 1.0], [-3.0, -1.0]])
    hi = np.array([[1.0, 2.0], [4.0, 5.0]])
    plo, phi = _product_box(lo, hi, 0, 1)          # [-2,1]x[-3,4] and [1,2]x[-1,5]
    np.testing.assert_array_equal(plo, [-8.0, -2.0])
    np.testing.assert_array_equal(phi, [6.0, 10.0])
    slo, shi = _product_box(lo, hi, 0, 0)          # squares of [-2,1] and [1,2]
    np.testing.assert_array_equal(slo, [0.0, 1.0])
    np.testing.assert_array_equal(shi, [4.0, 4.0])


@pytest.mark.parametrize("name", ["qb-2dof-vertical", "panda-sea"])
def test_check_stencil_agrees_with_the_fine_one(get_case, name):
    # the dense check's 3-point stencil against the 7-point one (itself checked against
    # analytic Pinocchio derivatives in test_dynamics): truncation h^2 f(3)/6 with a motion
    # of 2e-3 rad is ~1e-6 relative (measured <= 6e-6 on panda-sea); 2e-5 is still 50x
    # below the contract's default tolerance of 1e-3
    from flextopp.core.dynamics import project_dynamics
    c = get_case(name)
    s = np.linspace(0, 1, 301)
    fine, check = project_dynamics(c.robot, c.path, s), project_dynamics(c.robot, c.path, s,
                                                                           stencil=3)
    for k in ("m", "m1", "m2", "c", "c1", "c2", "g", "g1", "g2"):
        x, y = getattr(fine, k), getattr(check, k)
        assert np.abs(x - y).max() <= 2e-5 * (np.abs(x).max() + 1e-12), k


@pytest.mark.parametrize("name", ["qb-2dof-vertical", "panda-sea"])
def test_sampled_dynamics_agree_with_the_fine_stencil(get_case, name):
    # derivatives from 5-point differences of neighbouring samples (spacing 1/1200 in the
    # re-timed coordinate: truncation delta^4 f(6)/90 ~ 1e-9, round-off ~1e-10) against the
    # 7-point stencil; the two points at each end take the 3-point stencil (~1e-6, see
    # above); measured <= 6.4e-6, so 2e-5 as for the 3-point stencil
    from flextopp.core.dynamics import project_dynamics, project_dynamics_sampled
    from flextopp.path import EndClusteredPath
    c = get_case(name)
    for order in (2, 4):
        rp = EndClusteredPath(c.path, order)
        u = np.linspace(0, 1, 1201)
        fine, sampled = project_dynamics(c.robot, rp, u), project_dynamics_sampled(c.robot, rp, u)
        for k in ("m", "m1", "m2", "c", "c1", "c2", "g", "g1", "g2"):
            x, y = getattr(fine, k), getattr(sampled, k)
            assert np.abs(x - y).max() <= 2e-5 * (np.abs(x).max() + 1e-12), (order, k)


@pytest.mark.parametrize("name", ["qb-2dof-vertical", "panda-sea"])
@pytest.mark.parametrize("N", [12, 150])
def test_transcription_dynamics_agree_with_the_fine_stencil(get_case, name, N):
    # the transcription's rows take m, c, g from 3 RNEA a point and 5-point differences of
    # the neighbouring constraint points where they are at most 1/250 apart (N = 150:
    # 1/300 inside, 1/1200 in the end intervals, truncation ~1e-7), the 7-point stencil
    # elsewhere (where the spacing changes, and every point of a coarse grid: at N = 12 the
    # differences were off by ~1e-2 and a plan exceeded its bound by 1 %); against the
    # 7-point stencil (~1e-10): measured <= 1.6e-7 relative to each array's largest value
    # (N = 150; 2e-9 at N = 100, exact at N = 12), 2e-5 as above.  The optimum moves by
    # ~1e-9 relative, far below the discretisation error (2e-4, T_REL)
    from flextopp.core.dynamics import project_dynamics
    from flextopp.transcription import transcribe
    c = get_case(name)
    tr = transcribe(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=N))
    assert tr.pd is not None
    fine = project_dynamics(c.robot, tr.path, tr.u)
    for k in ("m", "m1", "m2", "c", "c1", "c2", "g", "g1", "g2"):
        x, y = getattr(fine, k), getattr(tr.pd, k)
        assert np.abs(x - y).max() <= 2e-5 * (np.abs(x).max() + 1e-12), k


@pytest.mark.parametrize("name,method", [("qb-2dof", "ed"), ("qb-2dof", "r"),
                                         ("qb-2dof-vertical", "ed")])
def test_dense_check_finds_the_peaks_of_a_refined_sampling(get_case, name, method):
    # the dense check (6 points an interval, 24 in the end intervals, and the parabola
    # vertices of the sampled maxima) against 200 points an interval with the 7-point
    # stencil: the peak of every bounded quantity agrees to 5e-4 of its bound plus 5e-4 of
    # itself, 2x below the contract's default PEAK_TOLERANCE = 1e-3 of the bound (measured
    # <= 1e-4 on these cases; peaks below 0.98 of a bound are read from the samples alone,
    # which misses them by up to ~1e-4); a sampled maximum alone misses narrow peaks at a
    # bound by up to ~1e-3
    from flextopp.core.quantities import Quantity
    from flextopp.trajectory import signals_at
    from flextopp.verify import REPORTED, normalised, resample_dense
    c = get_case(name)
    p = ft.plan(c.robot, c.path, c.bounds, method, options=ft.PlanOptions(grid=100,
                                                                          accuracy=False))
    dense = resample_dense(p.b, p.robot, p.path, p.bounds, p.constrained)
    u, vals = dense.u, dense.vals
    uf = np.linspace(0, 1, 100 * 200 + 1)
    ref = signals_at(p.b, p.robot, p.path, uf)[0]
    checked = 0
    for q in REPORTED + (Quantity.RIGID_TORQUE,):
        bd = p.bounds.get(q)
        if bd is None:
            continue
        rf = normalised(ref[q.value], *bd.at(p.path.phi(uf))).max(axis=0)
        r = normalised(vals[q.value], *bd.at(p.path.phi(u))).max(axis=0)
        np.testing.assert_allclose(r, rf, rtol=5e-4, atol=5e-4, err_msg=q.value)
        checked += 1
    assert checked >= 3 and u.size < 100 * 16


def test_kinematic_check_needs_no_dynamics_and_agrees_with_the_full_one(get_case):
    # bounds on link quantities only: the dense check evaluates the path's jet without RNEA
    # (path_jet, dynamics NaN); its signals equal those from the full projected dynamics at
    # the same points (the link forms use the path's derivatives alone: round-off only)
    from flextopp.core.dynamics import path_jet
    from flextopp.trajectory import signals_at
    from flextopp.verify import resample_dense
    c = get_case("qb-2dof-vertical")
    kin = ft.Bounds(link_velocity=c.bounds.link_velocity,
                    link_acceleration=c.bounds.link_acceleration)
    p = ft.plan(c.robot, c.path, kin, "r", options=ft.PlanOptions(grid=60, accuracy=False))
    assert p.status is ft.Status.OPTIMAL
    dense = resample_dense(p.b, p.robot, p.path, p.bounds, p.constrained)
    u, vals = dense.u, dense.vals
    assert set(vals) == {"link_velocity", "link_acceleration"}
    full = signals_at(p.b, p.robot, p.path, u)[0]
    for k, v in vals.items():
        np.testing.assert_allclose(v, full[k], rtol=1e-12, atol=1e-12)
    assert np.isnan(path_jet(c.robot, p.path, u[:3]).m).all()


def test_a_missing_extra_names_the_extra_to_install():
    from flextopp.errors import MissingExtraError, import_extra
    with pytest.raises(MissingExtraError, match=r"pip install 'flextopp\[global\]'") as e:
        import_extra("flextopp_no_such_module", "global mode", "global")
    assert isinstance(e.value, ImportError) and e.value.extra == "global"
    assert import_extra("math", "x", "y").sqrt(4.0) == 2.0


def test_bounded_cache_drops_the_least_recently_used():
    from flextopp.cache import BoundedCache
    c: BoundedCache[str, int] = BoundedCache(2)
    c["a"], c["b"] = 1, 2
    assert c["a"] == 1                               # a read makes "a" the most recent
    c["c"] = 3
    assert list(c) == ["a", "c"] and "b" not in c
    assert c.get_or_create("a", lambda: -1) == 1     # a hit: no build, "a" most recent
    assert c.get_or_create("d", lambda: 4) == 4
    assert list(c) == ["a", "d"]
    for i in range(50):
        c.get_or_create(str(i), lambda: i)
        assert len(c) <= 2
    assert list(c) == ["48", "49"] and c.maxsize == 2
    c.clear()
    assert len(c) == 0
    with pytest.raises(ValueError):
        BoundedCache(0)


def test_bounded_cache_builds_a_key_once_across_threads():
    from flextopp.cache import BoundedCache
    c: BoundedCache[int, object] = BoundedCache(8)
    calls: dict[int, int] = {}
    count = threading.Lock()
    start = threading.Barrier(16)

    def factory(key: int) -> object:
        with count:
            calls[key] = calls.get(key, 0) + 1
        threading.Event().wait(0.05)                 # a slow build: the others wait for it
        return object()

    got: list[tuple[int, object]] = []

    def worker(i: int) -> None:
        start.wait()
        key = i % 4
        got.append((key, c.get_or_create(key, lambda: factory(key))))

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert calls == {0: 1, 1: 1, 2: 1, 3: 1}
    assert len(got) == 16 and all(v is c[k] for k, v in got)
    # a build runs outside the cache's lock: one for another key completes meanwhile
    other = threading.Event()

    def waits_for_other() -> object:
        threading.Thread(target=lambda: (c.get_or_create(11, object), other.set())).start()
        assert other.wait(timeout=30)
        return object()

    c.get_or_create(10, waits_for_other)
    assert 10 in c and 11 in c

    # a factory that raises stores nothing; the next call builds
    def fails() -> object:
        raise RuntimeError("no")

    with pytest.raises(RuntimeError):
        c.get_or_create(12, fails)
    assert 12 not in c and c.get_or_create(12, lambda: "built") == "built"
    assert c._building == {}                         # nothing left of the builds


def test_isolated_child_returns_raises_times_out_and_reports_its_death():
    # the one fresh-interpreter helper of SCIP's solve and a batch's time-limited cases,
    # on standard-library functions: a value, the task's own exception, a time-out that
    # stops the child, and a child that exits without a result
    import time as _time

    from flextopp.isolate import ChildDied, Isolated, call_isolated
    assert call_isolated("math:sqrt", 6.25) == 2.5
    with pytest.raises(ValueError, match="math domain error"):
        call_isolated("math:sqrt", -1.0)
    child = Isolated("time:sleep")
    t0 = _time.monotonic()
    with pytest.raises(TimeoutError):
        child.call(30.0, timeout=0.5)
    # stopped at the time-out (the margin: the kill and the wait, < 1 s here; 20 s for a
    # busy machine)
    assert _time.monotonic() - t0 < 20.0 and not child.alive
    with pytest.raises(ChildDied, match="exit code 3"):
        call_isolated("os:_exit", 3)
