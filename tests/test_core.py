"""The projection core against the KKT conditions and an independent exact solver (quadprog)."""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from safefilter.core import INVALID_INPUT, M_MAX, N_MAX, OPTIMAL, RELAXED, Projector, project, project_interval
from safefilter.core.kernels import project_into, workspace
from tests.core_cases import (
    SIZES_M,
    SIZES_N,
    check_kkt,
    daqp_projection,
    least_violation_reference,
    quadprog_projection,
    random_problem,
    row_scale,
    violation_objective,
)

INSTANCES_PER_SIZE = 400  # 25 sizes -> 10,000 instances


def _solve(problem):
    u_nom, lb, ub, G, h = problem
    projector = Projector(u_nom.shape[0], G.shape[0])
    u, status, slack = projector.solve(u_nom, lb, ub, G, h, check=True)
    return u.copy(), status, slack.copy(), projector.dual.copy()


@pytest.mark.parametrize("n,m", list(itertools.product(SIZES_N, SIZES_M)))
def test_random_instances_kkt_and_quadprog(n, m):
    rng = np.random.default_rng(1000 * n + m)
    counts = {OPTIMAL: 0, RELAXED: 0}
    for _ in range(INSTANCES_PER_SIZE):
        problem = random_problem(rng, n, m)
        u, status, slack, dual = _solve(problem)
        assert status in counts
        counts[status] += 1
        assert np.all(np.isfinite(u))
        if status == OPTIMAL:
            check_kkt(*problem, u, dual)
            reference = quadprog_projection(*problem)
            np.testing.assert_allclose(u, reference, rtol=0, atol=1e-9 * max(1.0, np.abs(reference).max()))
            assert np.all(slack == 0.0)
        else:
            # quadprog must agree that no point satisfies rows and box
            with pytest.raises(ValueError, match="inconsistent"):
                quadprog_projection(*problem)
            u_nom, lb, ub, G, h = problem
            assert np.all(u >= lb) and np.all(u <= ub)
            np.testing.assert_allclose(slack, np.maximum(G @ u - h, 0.0), rtol=0, atol=1e-14)
            assert slack.max() > 0.0
    if m == 0:
        assert counts[RELAXED] == 0
    if m >= 4 and n <= 6:
        # the generator must exercise both branches where both occur
        assert counts[RELAXED] > 0 and counts[OPTIMAL] > 0


finite_floats = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@st.composite
def problems(draw):
    n = draw(st.integers(1, 6))
    m = draw(st.integers(0, 10))
    u_nom = draw(arrays(np.float64, n, elements=finite_floats))
    # coefficients either exactly zero or of a size quadprog (the reference) does not round away
    coefficient = st.one_of(st.just(0.0), st.floats(1e-6, 10), st.floats(-10, -1e-6))
    G = draw(arrays(np.float64, (m, n), elements=coefficient))
    h = draw(arrays(np.float64, m, elements=st.floats(-10, 10, allow_nan=False)))
    lo = draw(arrays(np.float64, n, elements=st.floats(-100, 0, allow_nan=False)))
    width = draw(arrays(np.float64, n, elements=st.floats(0, 100, allow_nan=False)))
    return u_nom, lo, lo + width, G, h


@settings(max_examples=int(os.environ.get("SAFEFILTER_HYPOTHESIS_EXAMPLES", "400")), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_hypothesis_problems(problem):
    u, status, slack, dual = _solve(problem)
    u_nom, lb, ub, G, h = problem
    assert np.all(np.isfinite(u)) and np.all(u >= lb) and np.all(u <= ub)
    reference, exitflag = daqp_projection(*problem)
    if exitflag != 1:  # daqp may call a tightly feasible problem infeasible
        reference = None
    if status == OPTIMAL:
        check_kkt(*problem, u, dual)
        if reference is not None:  # daqp's primal tolerance is 1e-6
            scale = max(1.0, np.abs(reference).max(), np.abs(G).max(initial=0.0))
            np.testing.assert_allclose(u, reference, rtol=0, atol=1e-6 * scale)
    else:
        assert status == RELAXED
        assert slack.max() > 0.0
        # where daqp finds a point within its tolerance, ours violates no more
        if reference is not None:
            assert violation_objective(G, h, reference) >= violation_objective(G, h, u) - 1e-12


# ------------------------------------------------------------------ degenerate cases


def _box(n, lo=-1.0, hi=1.0):
    return np.full(n, lo), np.full(n, hi)


def test_feasible_nominal_is_returned_unchanged():
    lb, ub = _box(3)
    G = np.array([[1.0, 1.0, 1.0]])
    u_nom = np.array([0.1, -0.2, 0.3])
    u, status, slack = project(u_nom, lb, ub, G, np.array([1.0]))
    assert status == OPTIMAL and np.array_equal(u, u_nom) and slack[0] == 0.0


def test_duplicate_and_parallel_rows():
    lb, ub = _box(2, -10, 10)
    row = np.array([1.0, 2.0])
    G = np.vstack([row, row, 3.0 * row, 0.5 * row])
    h = np.array([1.0, 1.0, 3.0, 0.4])  # the last one is the tightest: row.u <= 0.8
    u_nom = np.array([3.0, 3.0])
    u, status, slack = project(u_nom, lb, ub, G, h)
    expected = u_nom - (row @ u_nom - 0.8) / (row @ row) * row
    assert status == OPTIMAL
    np.testing.assert_allclose(u, expected, atol=1e-14)
    np.testing.assert_allclose(u, quadprog_projection(u_nom, lb, ub, G, h), atol=1e-12)


def test_zero_rows():
    lb, ub = _box(2)
    u_nom = np.array([2.0, 0.0])
    G = np.array([[0.0, 0.0], [1.0, 0.0]])
    # 0 <= 1 always holds: ignored
    u, status, slack = project(u_nom, lb, ub, G, np.array([1.0, 0.5]))
    assert status == OPTIMAL and np.allclose(u, [0.5, 0.0]) and np.all(slack == 0)
    # 0 <= -2 never holds: RELAXED, slack 2, the rest solved as usual
    u, status, slack = project(u_nom, lb, ub, G, np.array([-2.0, 0.5]))
    assert status == RELAXED
    np.testing.assert_allclose(u, [0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(slack, [2.0, 0.0])
    # one input, same
    u, status, slack = project(np.array([2.0]), [-1.0], [1.0], np.array([[0.0], [1.0]]), np.array([-2.0, 0.5]))
    assert status == RELAXED and u[0] == 0.5 and slack[0] == 2.0


def test_pair_of_rows_pinning_a_point():
    lb, ub = _box(2, -5, 5)
    G = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])
    h = np.array([1.0, -1.0, 0.0, 0.0])  # x + y = 1, x - y = 0
    u, status, slack = project(np.array([3.0, -2.0]), lb, ub, G, h)
    assert status == OPTIMAL
    np.testing.assert_allclose(u, [0.5, 0.5], atol=1e-15)
    # in one dimension: a <= u <= a
    u, status, _ = project(np.array([3.0]), [-5.0], [5.0], np.array([[2.0], [-2.0]]), np.array([1.4, -1.4]))
    assert status == OPTIMAL and u[0] == pytest.approx(0.7, abs=1e-15)


@pytest.mark.parametrize("side", ["lower", "upper", "both"])
def test_infinite_bounds(side):
    n = 3
    lb, ub = _box(n)
    if side in ("lower", "both"):
        lb[:] = -np.inf
    if side in ("upper", "both"):
        ub[:] = np.inf
    G = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    h = np.array([-3.0, -4.0])  # u0 <= -3, u1 >= 4: outside the finite box
    u_nom = np.array([5.0, -5.0, 7.0])
    u, status, slack = project(u_nom, lb, ub, G, h)
    try:
        reference = quadprog_projection(u_nom, lb, ub, G, h)
    except ValueError:
        reference = None
    if side == "both":
        assert status == OPTIMAL
        np.testing.assert_allclose(u, [-3.0, 4.0, 7.0], atol=1e-15)
    else:
        # one finite side always blocks one of the two rows
        assert status == RELAXED and reference is None
        assert np.all(np.isfinite(u))


@pytest.mark.parametrize("scale", [1e-8, 1e-4, 1.0, 1e4, 1e8])
def test_scales(scale):
    rng = np.random.default_rng(7)
    for _ in range(200):
        n, m = 4, 6
        u_nom, lb, ub, G, h = random_problem(rng, n, m)
        lb, ub = np.nan_to_num(lb, neginf=-3.0), np.nan_to_num(ub, posinf=3.0)
        # scale the rows and the whole geometry independently
        problem = (u_nom * scale, lb * scale, ub * scale, G / scale, h)
        u, status, slack, dual = _solve(problem)
        base_u, base_status, _, _ = _solve((u_nom, lb, ub, G, h))
        assert status == base_status
        np.testing.assert_allclose(u / scale, base_u, rtol=1e-9, atol=1e-9)
        if status == OPTIMAL:
            check_kkt(*problem, u, dual)
            # quadprog itself is not scale-robust: compare with its answer to the unscaled problem
            reference = quadprog_projection(u_nom, lb, ub, G, h) * scale
            np.testing.assert_allclose(u, reference, rtol=0, atol=1e-9 * np.abs(reference).max())


def test_exact_row_satisfaction_at_the_boundary():
    """A safety filter may not overshoot its row by a solver tolerance."""
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(2000):
        n = int(rng.integers(2, 8))
        G = rng.normal(size=(3, n))
        h = rng.normal(size=3)
        u_nom = rng.normal(size=n) * 10
        lb, ub = _box(n, -100, 100)
        u, status, _ = project(u_nom, lb, ub, G, h)
        if status == OPTIMAL:
            worst = max(worst, np.max((G @ u - h) / row_scale(G, h, u)))
    assert worst <= 1e-12 * 1e-2  # a few ulps, two orders below the contract


# ------------------------------------------------------------------ infeasible sets


def test_relaxed_answer_is_the_least_violation(subtests=None):
    rng = np.random.default_rng(11)
    checked = 0
    while checked < 60:
        n = int(rng.choice([2, 3, 6]))
        m = int(rng.choice([4, 8]))
        problem = random_problem(rng, n, m)
        u, status, slack, _ = _solve(problem)
        if status != RELAXED:
            continue
        u_nom, lb, ub, G, h = problem
        reference = least_violation_reference(u_nom, lb, ub, G, h, rng)
        ours = violation_objective(G, h, u)
        assert ours <= reference * (1 + 1e-7) + 1e-12, f"violation {ours} > reference {reference}"
        assert ours >= reference * (1 - 1e-6) - 1e-9  # the reference is not worse than a local answer
        checked += 1


def test_relaxed_one_input_exact():
    """One input: the minimiser of sum (g_i u - h_i)_+^2 on [lb, ub], by a fine grid and a scalar minimiser."""
    from scipy.optimize import minimize_scalar

    rng = np.random.default_rng(5)
    done = 0
    while done < 200:
        m = int(rng.integers(2, 9))
        g = rng.normal(size=m)
        h = rng.normal(size=m)
        lb, ub = sorted(rng.normal(size=2) * 2)
        slack = np.empty(m)
        u, status = project_interval(0.3, lb, ub, g, h, slack)
        if status != RELAXED:
            continue
        f = lambda x: float(np.sum(np.maximum(g * x - h, 0.0) ** 2))  # noqa: E731
        grid = np.linspace(lb, ub, 20001)
        x_grid = grid[np.argmin([f(x) for x in grid])]
        res = minimize_scalar(f, bounds=(max(lb, x_grid - 1e-3 * (ub - lb)), min(ub, x_grid + 1e-3 * (ub - lb))),
                              method="bounded", options=dict(xatol=1e-13))
        assert f(u) <= f(res.x) + 1e-13
        assert abs(u - res.x) <= 1e-6 * max(1.0, abs(u))
        np.testing.assert_allclose(slack, np.maximum(g * u - h, 0.0), atol=1e-15)
        done += 1


def test_paper_numbers_one_input():
    """The cruise row on the paper's numbers at steady state: (k/tau) u <= v_f/tau with k u_min > v_f."""
    tau, k, v_f, u_min, u_max = 0.3, 1.2, 0.1, 0.1, 0.4
    slack = np.empty(1)
    u, status = project_interval(0.4, u_min, u_max, np.array([k / tau]), np.array([v_f / tau]), slack)
    assert status == RELAXED and u == u_min
    assert slack[0] == pytest.approx((k * u_min - v_f) / tau, rel=1e-15)


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "field,value",
    [
        ("u_nom", np.nan),
        ("u_nom", np.inf),
        ("G", np.nan),
        ("G", -np.inf),
        ("h", np.nan),
        ("h", -np.inf),
        ("lb", np.nan),
        ("ub", np.nan),
        ("lb", np.inf),
        ("ub", -np.inf),
    ],
)
@pytest.mark.parametrize("n", [1, 3])
def test_invalid_values_give_a_finite_fallback(field, value, n):
    lb, ub = np.full(n, 0.1), np.full(n, 0.4)
    args = dict(u_nom=np.full(n, 0.3), lb=lb.copy(), ub=ub.copy(), G=np.ones((2, n)), h=np.ones(2))
    args[field] = args[field].copy()
    args[field].flat[0] = value
    u, status, slack = project(**args)
    assert status == INVALID_INPUT
    assert np.all(np.isfinite(u)) and np.all(slack == 0.0)
    # inside the box where the box is finite: the admissible point nearest zero
    lo = np.where(np.isfinite(args["lb"]), args["lb"], -np.inf)
    hi = np.where(np.isfinite(args["ub"]), args["ub"], np.inf)
    ok = lo <= hi
    assert np.all(u[ok] >= lo[ok]) and np.all(u[ok] <= hi[ok])
    assert np.all(u[1:] == 0.1)


def test_lower_above_upper_is_invalid():
    u, status, slack = project(np.array([0.0, 0.0]), [0.5, -1.0], [0.2, 1.0], np.zeros((0, 2)), np.zeros(0))
    assert status == INVALID_INPUT and np.all(np.isfinite(u)) and u[1] == 0.0
    slack1 = np.empty(1)
    u1, status1 = project_interval(0.0, 0.5, 0.2, np.array([1.0]), np.array([1.0]), slack1)
    assert status1 == INVALID_INPUT and np.isfinite(u1)


def test_positive_infinite_h_disables_the_row():
    u, status, slack = project(np.array([2.0, 2.0]), [-5, -5], [5, 5], np.array([[1.0, 0.0], [0.0, 1.0]]),
                               np.array([np.inf, 1.0]))
    assert status == OPTIMAL and np.array_equal(u, [2.0, 1.0]) and np.array_equal(slack, [0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(u_nom=np.zeros((2, 2))), "u_nom"),
        (dict(u_nom=np.zeros(N_MAX + 1)), "u_nom"),
        (dict(lb=np.zeros(3)), "lb"),
        (dict(ub=np.zeros(1)), "ub"),
        (dict(G=np.zeros((1, 3))), "G"),
        (dict(G=np.zeros((M_MAX + 1, 2)), h=np.zeros(M_MAX + 1)), "G"),
        (dict(h=np.zeros(3)), "h"),
    ],
)
def test_wrong_shapes_raise_value_error_naming_the_argument(kwargs, name):
    args = dict(u_nom=np.zeros(2), lb=-np.ones(2), ub=np.ones(2), G=np.zeros((1, 2)), h=np.zeros(1))
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        project(**args)


def test_projector_rejects_sizes():
    with pytest.raises(ValueError, match="n must"):
        Projector(0, 1)
    with pytest.raises(ValueError, match="m must"):
        Projector(2, M_MAX + 1)


# ------------------------------------------------------------------ hot path


@numba.njit
def _allocate_one():
    return np.empty(3)


@numba.njit
def _solve_repeatedly(times, u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    status = 0
    for _ in range(times):
        status = project_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork)
    return status


def test_no_allocation_per_call():
    """numba's runtime counts every array it allocates: the kernel makes none.

    Counted inside a compiled loop (passing arrays in from Python counts
    their wrappers): 1 call and 200 calls must allocate the same.
    """
    from numba.core.runtime import _nrt_python as _nrt
    from numba.core.runtime import rtsys

    rng = np.random.default_rng(0)
    cases = [random_problem(rng, n, m) for n, m in [(1, 4), (2, 4), (6, 8), (16, 64)] for _ in range(5)]
    _nrt.memsys_enable_stats()
    try:
        for u_nom, lb, ub, G, h in cases:
            n, m = u_nom.shape[0], G.shape[0]
            arrays = (np.empty(n), np.empty(m), np.empty(m + n), *workspace())
            counts = []
            for times in (1, 200):
                before = rtsys.get_allocation_stats().alloc
                _solve_repeatedly(times, u_nom, lb, ub, G, h, *arrays)
                counts.append(rtsys.get_allocation_stats().alloc - before)
            assert counts[0] == counts[1], f"n={n}, m={m}: {counts[1] - counts[0]} allocations in 199 calls"
        # the counter itself works: a compiled np.empty is counted
        before = rtsys.get_allocation_stats().alloc
        _allocate_one()
        assert rtsys.get_allocation_stats().alloc > before
    finally:
        _nrt.memsys_disable_stats()


@pytest.fixture
def world_readable_dir():
    # pytest's tmp_path lives under a 0700 folder that another user cannot enter
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="safefilter-readonly-"))
    os.chmod(folder, 0o755)
    yield folder
    for path, dirs, files in os.walk(folder):
        os.chmod(path, 0o755)
    shutil.rmtree(folder, ignore_errors=True)


def test_read_only_install_still_imports_and_runs(world_readable_dir):
    """The package folder read-only and no writable home: numba's cache must go elsewhere."""
    tmp_path = world_readable_dir
    source = Path(__file__).resolve().parents[1] / "safefilter"
    target = tmp_path / "site" / "safefilter"
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
    script = textwrap.dedent(
        """
        import numpy as np, numba, safefilter.core as core
        u, status, slack = core.project(np.array([2.0, 0.0]), [-1, -1], [1, 1], np.array([[1.0, 1.0]]), np.array([0.5]))
        assert status == core.OPTIMAL and abs(u.sum() - 0.5) < 1e-12, (u, status)
        print("CACHE", numba.config.CACHE_DIR)
        """
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_CACHE_DIR", "XDG_CACHE_HOME"))}
    env["PYTHONPATH"] = str(target.parent)
    env["HOME"] = "/nonexistent"
    env["TMPDIR"] = str(tmp_path / "tmp")
    (tmp_path / "tmp").mkdir()
    if os.geteuid() == 0:
        # root writes through permission bits: run as 'nobody' instead
        os.chmod(tmp_path / "tmp", 0o777)
        for folder, dirs, files in os.walk(tmp_path / "site"):
            os.chmod(folder, 0o755)
        command = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-c", script]
        probe = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable,
                                "-c", "import numba"], env=env, capture_output=True)
        if probe.returncode != 0:
            pytest.skip(f"user nobody cannot run this interpreter: {probe.stderr.decode()[-200:]}")
    else:
        for folder, dirs, files in os.walk(tmp_path / "site"):
            os.chmod(folder, 0o555)
        command = [sys.executable, "-c", script]
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"CACHE {tmp_path / 'tmp'}" in result.stdout
    assert not (target / "core" / "__pycache__").exists() or not any(
        p.suffix in (".nbi", ".nbc") for p in (target / "core" / "__pycache__").iterdir()
    )
    assert any(p.suffix == ".nbi" for p in (tmp_path / "tmp").rglob("*"))
