"""The two-input solve (``safefilter.core.planar``) against the general code it shortcuts.

``project_into``, ``project_warm_into`` and the packed entries (``Projector``) try
``planar.planar_solve`` first for ``n = 2``. Its answer must be the general path's
(``kernels._project``: the lean pass, else the careful solver) bit for bit wherever the
active set is unique, its declined cases must reach that path unchanged, and what it
accepts must be the projection: KKT to 1e-12, within the contract, the answer of
independent checks (quadprog; an exact KKT certificate in rational arithmetic).

Where the two could differ in the last bits: where the two searches can end on different
active sets -- ``u_nom`` within a few ulps of a row (their "violated" thresholds differ by
up to sqrt(2) in the row's norm), or a third line through a vertex with a zero
multiplier. Near duplicates and slabs tight at the answer, the other source (the
multiplier on one copy or the other, the vertex of nearly parallel lines moved by
rounding times their 1/sin), the planar solve declines. None seen in this corpus.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from safefilter.core import INVALID_INPUT, OPTIMAL, Projector, kernels, planar
from safefilter.core.kernels import CONTRACT, project_into, project_warm_into, workspace
from tests.core.core_cases import (
    DEGENERATE_FAMILIES,
    check_kkt,
    exact_certificate,
    degenerate_problem,
    quadprog_projection,
    random_problem,
    row_scale,
)


def _outputs(m):
    return (np.empty(2), np.empty(m), np.empty(m + 2), *workspace())


def _general(problem):
    """The general path alone (``kernels._project``, which never calls the planar solve)."""
    out = _outputs(problem[3].shape[0])
    status = kernels._project(*problem, *out, False)
    return status, out[0].copy(), out[1].copy(), out[2].copy()


def _entry(problem, entry=project_into):
    out = _outputs(problem[3].shape[0])
    status = entry(*problem, *out)
    return status, out[0].copy(), out[1].copy(), out[2].copy()


def _planar_accepts(problem):
    m = problem[3].shape[0]
    record = np.zeros(kernels.N_MAX + 1, dtype=np.int64)
    return planar.planar_project(*problem, np.empty(2), np.empty(m), np.empty(m + 2), record) >= 0


def _near_parallel(rng):
    """Two active rows at an angle of 1e-10 .. 1e-4 radians, through a point near the nominal."""
    angle = 10.0 ** rng.uniform(-10, -4)
    base = rng.uniform(0, 2 * np.pi)
    G = np.array([[np.cos(base), np.sin(base)], [np.cos(base + angle), np.sin(base + angle)]])
    G *= 10.0 ** rng.integers(-3, 4, size=(2, 1))
    x0 = rng.normal(size=2)
    h = G @ x0
    u_nom = x0 + 3.0 * (G[0] + G[1]) / np.linalg.norm(G[0] + G[1])
    return u_nom, np.full(2, -10.0), np.full(2, 10.0), G, h


def _odd(rng):
    """Data the planar solve must leave to the general code: invalid values, rows that are
    off, tiny or huge, bounds crossing or infinite."""
    u_nom, lb, ub, G, h = random_problem(rng, 2, 4)
    kind = rng.integers(8)
    if kind == 0:
        h[rng.integers(4)] = np.nan
    elif kind == 1:
        G[rng.integers(4), rng.integers(2)] = rng.choice([np.inf, -np.inf, np.nan])
    elif kind == 2:
        lb[0], ub[0] = 1.0, -1.0
    elif kind == 3:
        h[rng.integers(4)] = np.inf  # a row off: allowed, the planar solve answers
    elif kind == 4:
        G[rng.integers(4)] *= 1e-160  # its squared norm underflows the planar range
    elif kind == 5:
        G[rng.integers(4)] = 0.0
        h[rng.integers(4)] = -1.0
    elif kind == 6:
        u_nom[0] = rng.choice([np.nan, np.inf, 1e200])
    else:
        lb[1] = np.inf
    return u_nom, lb, ub, G, h


def _edge_case(rng, kind):
    """Answers where the search's last steps are decided by rounding (issue 8's degenerate
    vertices at n = 2), at scales 1e-4 .. 1e4 and rows scaled by 1e-8 .. 1e8:

    - ``corner``: a row through a corner of the box, ``u_nom`` beyond it along the row's
      normal (chosen so that the multiplier is the row's alone): the answer is the corner,
      the two bounds tight with zero multipliers, the projection onto the row lands on
      them to rounding (inside or an ulp out: the clip decides);
    - ``cone_edge``: the vertex of two rows, ``u_nom`` beyond it along one normal: the
      other row's multiplier is zero, its sign rounding;
    - ``far_nominal``: ``u_nom`` 1e6 .. 1e9 beyond a bound, a row violated by 1e-13 ..
      1e-9 relative at the projection onto the bound -- below the search's threshold
      (ulps of ``||u_nom||``), above the check's: the general code's case."""
    scale = 10.0 ** rng.integers(-4, 5)
    lb, ub = -rng.uniform(0.5, 2.0, 2) * scale, rng.uniform(0.5, 2.0, 2) * scale
    row_factor = 10.0 ** rng.integers(-8, 9)
    if kind == "corner":
        signs = rng.choice([-1.0, 1.0], size=2)
        corner = np.where(signs > 0, ub, lb)
        g = rng.uniform(0.2, 1.0, 2) * signs
        g[rng.integers(2)] *= -1.0  # not in the cone of the two bound normals
        u_nom = corner + rng.uniform(0.1, 3.0) * scale * g / np.linalg.norm(g)
        G = g[None] * row_factor
        h = G @ corner
    elif kind == "cone_edge":
        x0 = rng.uniform(-0.4, 0.4, 2) * scale
        G = rng.normal(size=(2, 2)) * 10.0 ** rng.integers(-8, 9, size=(2, 1))
        h = G @ x0
        u_nom = x0 + rng.uniform(0.1, 3.0) * scale * G[0] / np.linalg.norm(G[0])
        ub = 2.0 * np.maximum(np.abs(u_nom), np.abs(x0)) + scale  # the box out of it
        lb = -ub
    else:
        side = rng.integers(2)
        u_nom = rng.uniform(-0.5, 0.5, 2) * scale
        u_nom[side] = ub[side] + scale * 10.0 ** rng.uniform(6, 9)
        answer = np.clip(u_nom, lb, ub)
        g = rng.normal(size=2)
        g[side] = abs(g[side])
        G = g[None] * row_factor
        h = G @ answer - np.abs(G @ answer) * 10.0 ** rng.uniform(-13, -9) - 1e-13 * np.abs(G).max() * scale
    return u_nom, lb, ub, G, h


EDGE_CASES = ("corner", "cone_edge", "far_nominal")


def _corpus(seed):
    """``(label, problem)``: random problems of 0 .. 16 rows, the degenerate families of
    issue 8 at scales 1e-4 .. 1e4 (rows scaled by 1e-8 .. 1e8), near-parallel pairs, odd data."""
    rng = np.random.default_rng(seed)
    for m in (0, 1, 2, 3, 4, 8, 16):
        for _ in range(500):
            yield "random", random_problem(rng, 2, m)
    for family in DEGENERATE_FAMILIES:
        for scale in (1e-4, 1e-2, 1.0, 1e2, 1e4):
            for _ in range(60):
                yield family, degenerate_problem(rng, 2, family, scale)[0]
    for _ in range(300):
        yield "near_parallel", _near_parallel(rng)
    for _ in range(400):
        yield "odd", _odd(rng)
    for kind in EDGE_CASES:
        for _ in range(300):
            yield kind, _edge_case(rng, kind)


def test_planar_solve_is_the_general_answer_bit_for_bit():
    """Status, ``u``, ``slack`` and multipliers of ``project_into`` are the general path's
    exactly, on the problems the planar solve answers and on those it declines. It answers nearly all the feasible
    problems itself (else this compares the general code with itself) and none that the
    general code does not call OPTIMAL."""
    answered = {}
    optimal = {}
    for label, problem in _corpus(2):
        general = _general(problem)
        entry = _entry(problem)
        accepted = _planar_accepts(problem)
        optimal[label] = optimal.get(label, 0) + (general[0] == OPTIMAL)
        answered[label] = answered.get(label, 0) + accepted
        if accepted:
            assert general[0] == OPTIMAL, (label, problem)
        assert entry[0] == general[0], (label, problem)
        for got, want in zip(entry[1:], general[1:]):
            assert np.array_equal(got, want), (label, accepted, problem, entry, general)
    for label in ("random", "around_point", "opposite_tight"):
        assert answered[label] >= 0.97 * optimal[label], (label, answered[label], optimal[label])
    # nearly parallel lines (sin < 1e-6), near duplicates and slabs tight at the answer
    # (single_point, thin_slab, duplicates), invalid data: mostly the general code's
    assert 0 < answered["near_parallel"] < 0.6 * optimal["near_parallel"]
    for label in ("single_point", "thin_slab", "duplicates"):
        assert answered[label] <= 0.1 * optimal[label], (label, answered[label], optimal[label])
    assert 0 < answered["odd"] < optimal["odd"]


def _exact_planar_projection(u_nom, lb, ub, G, h):
    """The projection in exact rational arithmetic (the floats as given), by enumeration:
    ``u_nom``, its projection onto each line, each vertex of two lines; the nearest
    feasible candidate. Returns ``(u, sine)``, ``sine`` the sine of the angle of its two
    lines for a vertex (its conditioning), else 1."""
    lines = [(Fraction(G[i, 0]), Fraction(G[i, 1]), Fraction(h[i])) for i in range(G.shape[0]) if np.isfinite(h[i])]
    for j in range(2):
        e = [Fraction(0), Fraction(0)]
        e[j] = Fraction(1)
        if np.isfinite(ub[j]):
            lines.append((e[0], e[1], Fraction(ub[j])))
        if np.isfinite(lb[j]):
            lines.append((-e[0], -e[1], -Fraction(lb[j])))
    x = (Fraction(u_nom[0]), Fraction(u_nom[1]))
    candidates = [(x, 1.0)]
    for a, (g0, g1, c) in enumerate(lines):
        t = (g0 * x[0] + g1 * x[1] - c) / (g0 * g0 + g1 * g1)
        candidates.append(((x[0] - t * g0, x[1] - t * g1), 1.0))
        for f0, f1, d in lines[a + 1:]:
            cross = g0 * f1 - g1 * f0
            if cross != 0:
                sine = abs(float(cross)) / np.hypot(float(g0), float(g1)) / np.hypot(float(f0), float(f1))
                candidates.append((((c * f1 - d * g1) / cross, (g0 * d - f0 * c) / cross), sine))
    best = None
    for (v0, v1), sine in candidates:
        if all(g0 * v0 + g1 * v1 <= c for g0, g1, c in lines):
            distance = (v0 - x[0]) ** 2 + (v1 - x[1]) ** 2
            if best is None or distance < best[0]:
                best = (distance, np.array([float(v0), float(v1)]), sine)
    assert best is not None, "no feasible candidate: the problem is infeasible"
    return best[1], best[2]


def test_planar_answers_are_the_projection():
    """What the planar solve accepts is the projection: bounds exact, rows within the
    contract, KKT to 1e-12, and the projection to 1e-9: quadprog's answer on random problems, the exact
    answer (rational arithmetic) at ill-conditioned vertices, an exact KKT certificate elsewhere."""
    checked = 0
    for label, problem in _corpus(3):
        if label == "odd" or not _planar_accepts(problem):
            continue
        status, u, slack, dual = _entry(problem)
        u_nom, lb, ub, G, h = problem
        assert status == OPTIMAL and np.all(slack == 0.0)
        assert np.all(lb <= u) and np.all(u <= ub)
        assert kernels._contract_excess(G, h, u) <= CONTRACT
        assert np.all(dual[:G.shape[0]] >= 0.0)
        check_kkt(*problem, u, dual, tol_kkt=1e-12, tol_feas=1e-12)
        size = 1.0 + np.abs(u).max()
        if label == "random":
            reference = quadprog_projection(*problem)
            assert np.abs(u - reference).max() <= 1e-9 * size, (label, problem)
        if label in ("near_parallel",) + EDGE_CASES or (label == "random" and checked % 10 == 0):
            # quadprog and daqp move an ill-conditioned vertex by their tolerances / sin:
            # the exact answer in rational arithmetic instead, to rounding / sin
            # to rounding, plus what the contract lets a row be violated by, as a distance
            # (its floor of 1 is a large distance for a row of small coefficients)
            reference, sine = _exact_planar_projection(*problem)
            finite = np.isfinite(h)
            norms = np.linalg.norm(G[finite], axis=1)
            leeway = np.max(CONTRACT * row_scale(G[finite], h[finite], u) / norms, initial=0.0)
            assert np.abs(u - reference).max() <= (1e-14 * size + leeway) / sine, (label, problem)
            checked += 1
            continue
        # certified in exact arithmetic (no other solver's rounding): the exact projection of a point
        # within 1e-11 of u_nom onto the set with rows moved within the contract
        shift, residual = exact_certificate(*problem, u, dual)
        assert shift <= CONTRACT and residual <= 1e-11 * size, (label, problem, shift, residual)
        checked += 1
    assert checked >= 3500


def test_planar_multipliers_by_kind_of_line():
    """The multiplier of each kind of active line, in the general path's conventions:
    a row's is its distance moved over its norm, an upper bound's is positive, a lower
    bound's negative, and the two active lines of a vertex carry both parts."""
    lb, ub = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    no_rows = np.zeros((0, 2)), np.zeros(0)
    # upper bound of u_0, lower bound of u_1
    status, u, _, dual = _entry((np.array([3.0, -2.5]), lb, ub, *no_rows))
    assert status == OPTIMAL and np.array_equal(u, [1.0, -1.0]) and np.array_equal(dual, [2.0, -1.5])
    # a row 2 u_0 + 2 u_1 <= 1 (norm 2 sqrt 2) from u_nom = (1, 1): distance (4 - 1) / (2 sqrt 2)
    G, h = np.array([[2.0, 2.0]]), np.array([1.0])
    status, u, _, dual = _entry((np.array([0.9, 0.9]), lb, ub, G, h))
    assert status == OPTIMAL
    np.testing.assert_allclose(u, [0.25, 0.25], rtol=0, atol=1e-15)
    np.testing.assert_allclose(dual, [0.325, 0.0, 0.0], rtol=1e-14)
    # the vertex of the row 4 u_1 <= 2 and the bound u_0 <= 1, from (3, 2): u = (1, 0.5)
    G, h = np.array([[0.0, 4.0]]), np.array([2.0])
    status, u, _, dual = _entry((np.array([3.0, 2.0]), lb, ub, G, h))
    assert status == OPTIMAL and np.array_equal(u, [1.0, 0.5])
    np.testing.assert_allclose(dual, [1.5 / 4.0, 2.0, 0.0], rtol=1e-15)
    assert _planar_accepts((np.array([3.0, 2.0]), lb, ub, G, h))


def _drifting(rng, m, steps, drift):
    u_nom, lb, ub, G, h = random_problem(rng, 2, m)
    direction = rng.standard_normal(2)
    return [(u_nom + drift * t * direction, lb, ub, G, h) for t in range(steps)]


@pytest.mark.parametrize("m", [1, 4, 8])
def test_warm_entries_and_projector_equal_cold_bit_for_bit(m):
    """``project_warm_into``, ``Projector`` (packed and bound, cold and warm) return
    ``project_into``'s answer exactly on drifting sequences (the active set changing now
    and then), and the active set the planar solve records is the general path's."""
    rng = np.random.default_rng(40 + m)
    warm_out = _outputs(m)
    projectors = [Projector(2, m), Projector(2, m, warm_start=True)]
    bound = [Projector(2, m), Projector(2, m, warm_start=True)]
    for _ in range(8):
        for problem in _drifting(rng, m, 30, 0.05):
            cold = _entry(problem)
            status = project_warm_into(*problem, *warm_out)
            assert status == cold[0]
            for got, want in zip(warm_out[:3], cold[1:]):
                assert np.array_equal(got, want)
            for projector in projectors:
                u, status, slack = projector.solve(*problem)
                assert status == cold[0] and np.array_equal(u, cold[1]) and np.array_equal(slack, cold[2])
                assert np.array_equal(projector.dual, cold[3])
            for projector in bound:
                u, status, slack = projector.bind(*problem).solve()
                assert status == cold[0] and np.array_equal(u, cold[1]) and np.array_equal(projector.dual, cold[3])
            if _planar_accepts(problem):
                general = _outputs(m)
                kernels._project(*problem, *general, False)
                out = _outputs(m)
                project_into(*problem, *out)
                record = slice(kernels._IOFF_WARM, kernels.IWORK_SIZE)
                q = general[4][record][0]
                assert q >= 0 and np.array_equal(out[4][record][:q + 1], general[4][record][:q + 1])


def test_invalid_two_input_data_is_answered_by_the_general_code():
    """NaN in a row, crossing bounds: ``INVALID_INPUT`` with the general code's fallback point."""
    u_nom, lb, ub = np.array([0.5, 2.0]), np.array([-1.0, 0.2]), np.array([1.0, 1.0])
    G, h = np.array([[1.0, 1.0]]), np.array([np.nan])
    status, u, slack, dual = _entry((u_nom, lb, ub, G, h))
    assert status == INVALID_INPUT and np.array_equal(u, [0.0, 0.2])
    assert not _planar_accepts((u_nom, lb, ub, G, h))
