"""Closed-loop safety: ``robust`` keeps c <= 0 for every plant in its box; the others are measured."""

import numpy as np
import pytest

from safefilter import PAPER, FrontCar, simulate
from safefilter.cli import COMPARE_PARAMS

BOX_TAU = np.linspace(COMPARE_PARAMS["tau_lo"], COMPARE_PARAMS["tau_hi"], 4)
BOX_K = np.linspace(COMPARE_PARAMS["k_lo"], COMPARE_PARAMS["k_hi"], 4)
FRONTS = {
    "constant": FrontCar(profile="constant", p0=4.0, v0=0.1),
    "braking": FrontCar(profile="braking", p0=4.0, v0=0.1, t_brake=5.0, decel=0.1),
    "stop_and_go": FrontCar(profile="stop_and_go", p0=4.0, v0=0.1, t_brake=5.0, decel=0.1, stop_duration=2.0),
    "hard_braking": FrontCar(profile="braking", p0=3.0, v0=0.3, t_brake=3.0, decel=0.5),
}
# The feasible variant: u_min = 0 lets the ego stop, so a safe input exists forever.
FEASIBLE = PAPER.params.replace(u_min=0.0, **COMPARE_PARAMS)


def _grid(mode, front):
    out = {}
    for tau_hat in BOX_TAU:
        for k_hat in BOX_K:
            sc = PAPER.replace(params=FEASIBLE, front=front, tau_hat=float(tau_hat), k_hat=float(k_hat))
            out[(float(tau_hat), float(k_hat))] = simulate(sc, mode=mode, controller=(0.3, 1.2))
    return out


@pytest.mark.parametrize("profile", list(FRONTS))
def test_robust_is_safe_for_every_plant_in_its_box(profile, record_property):
    runs = _grid("robust", FRONTS[profile])
    worst = max(tr.max_c for tr in runs.values())
    record_property("robust_max_c", worst)
    for plant, tr in runs.items():
        assert tr.max_c <= 1e-9, f"robust violated c <= 0 by {tr.max_c:.3e} m on plant {plant}"
        assert np.all(np.isfinite(tr.u))
        assert np.all((tr.u >= FEASIBLE.u_min) & (tr.u <= FEASIBLE.u_max))


@pytest.mark.parametrize("profile", list(FRONTS))
def test_hocbf_and_paper_violate_under_model_mismatch(profile, record_property):
    """The non-robust laws on the same runs: they do cross the line on some plant of the box.
    The size is recorded (``record_property``) and printed; it is measured, not expected."""
    for mode in ("hocbf", "paper"):
        runs = _grid(mode, FRONTS[profile])
        plant, tr = max(runs.items(), key=lambda kv: kv[1].max_c)
        record_property(f"{mode}_max_c", tr.max_c)
        print(f"{profile}: {mode} worst violation {tr.max_c:.4f} m on plant (tau_hat, k_hat) = {plant}")
        assert tr.max_c > 0.0, f"{mode} stayed safe on every plant of the box ({tr.max_c:.3e})"


def test_robust_holds_the_gap_on_the_paper_numbers_over_the_horizon(record_property):
    """The paper's own U = [0.1, 0.4], where the paper's law overshoots by ~0.4 m: ``robust``
    (gains 0.3) keeps c <= 0 over the 15 s for every plant of its box. Not forever: k_hat*u_min
    exceeds v_f, so the rows do become infeasible on some ticks (RELAXED) -- the state stays safe."""
    cp = PAPER.params.replace(**COMPARE_PARAMS)
    worst = -np.inf
    for tau_hat in BOX_TAU:
        for k_hat in BOX_K:
            tr = simulate(PAPER.replace(params=cp, tau_hat=float(tau_hat), k_hat=float(k_hat)), mode="robust")
            worst = max(worst, tr.max_c)
            assert tr.max_c <= 1e-9, f"robust violated c <= 0 by {tr.max_c:.3e} m on plant {(tau_hat, k_hat)}"
    record_property("robust_max_c_paper_numbers", worst)
    paper_law = simulate(PAPER, mode="paper", controller=(0.3, 1.2))
    assert paper_law.max_c > 0.3  # the paper's law on the same numbers, for contrast


def test_robust_never_raises_on_the_infeasible_paper_numbers():
    """On the paper's U = [0.1, 0.4] the rows become infeasible (k_hat*u_min > v_f): RELAXED, finite, in U."""
    from safefilter.core import RELAXED

    cp = PAPER.params.replace(**COMPARE_PARAMS)
    tr = simulate(PAPER.replace(params=cp), mode="robust")
    assert np.any(tr.status == RELAXED)
    relaxed = tr.status == RELAXED
    assert np.all(tr.u[relaxed] == cp.u_min)  # the least-violating command: c'' increases with u
    assert np.all(tr.slack[relaxed] > 0.0)
    assert np.all(tr.slack[~relaxed] <= 1e-12)  # the core's contract: OPTIMAL rows hold to 1e-12
    assert np.all(np.isfinite(tr.u))
