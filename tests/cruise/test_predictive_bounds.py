"""The predictive oracle (tests/cruise/predictive_oracle.py): its Python tick is the compiled one, and its floors are the optimum's.

The README's bounds on the predictive nominal (section "The predictive nominal") rest on two
pieces of that script that are not the shipped code: the adaptive tick re-done in Python (to
change the rows' bound) and a dense QP for the optimum with an end condition. These tests hold
them to the shipped code: the Python tick must give the compiled tick's closed loop, and the
dense QP without an end condition must give ``safefilter.tools.optimum.true_optimum``'s ``J*``, with
the end conditions ordered as their feasible sets are nested.
"""


import pytest

from safefilter.tools.optimum import true_optimum
from safefilter.cruise.params import CruiseParams
from safefilter.tools.study import StudyConfig, draw_scenario

from tests.cruise import predictive_oracle as bounds

CONFIG = StudyConfig(plants=3, seed=0, v_noise=0.002, p_noise=0.002, modes=("adaptive",), nominals=("predictive",),
                     params=CruiseParams().replace(**bounds.BEST))


@pytest.mark.parametrize("plant", [0, 1, 2])
def test_python_tick_is_the_compiled_tick(plant):
    scenario = draw_scenario(CONFIG, plant)
    params = CONFIG.controller_params("predictive")
    J_compiled, c_compiled = bounds.run(scenario, params)
    J_python, c_python = bounds.run_python(scenario, params, rows="box")
    assert J_python == pytest.approx(J_compiled, rel=1e-9, abs=0.0)
    assert c_python == pytest.approx(c_compiled, rel=1e-9, abs=1e-12)
    # and the experiment's knobs do change the loop (the comparison above is not vacuous)
    J_dither, _ = bounds.run_python(scenario, params, rows="box", dither=0.01)
    assert J_dither != pytest.approx(J_compiled, rel=1e-6)


@pytest.mark.parametrize("plant", [0, 1, 2])
def test_floors_are_the_optimum_with_an_end_condition(plant):
    scenario = draw_scenario(CONFIG, plant)
    params = CONFIG.controller_params("predictive")
    j_star = true_optimum(scenario).J
    free = bounds.floor_cost(scenario, params, None)
    braking = bounds.floor_cost(scenario, params, "brake")
    lead = bounds.floor_cost(scenario, params, "H")
    assert free == pytest.approx(j_star, rel=1e-5)
    # H_N <= 0 implies that braking keeps c <= 0 (u_min = 0 < v_f/k), which implies nothing at all
    assert free <= braking * (1 + 1e-6)
    assert braking <= lead * (1 + 1e-6)


def _largest_c(u, c, v, v_f, tau, k, params, hold_points=200, tail=20.0, tail_points=4000):
    """The largest c along "u for one tick, then u_min", the plant (tau, k), sampled densely."""
    import numpy as np

    dt, xi, u_b = params.dt, params.xi, params.u_min
    t = np.linspace(0.0, dt, hold_points)
    hold = c + xi * (k * u * t + tau * -np.expm1(-t / tau) * (v - k * u) - v_f * t)
    e = np.exp(-dt / tau)
    c1 = hold[-1]
    v1 = k * u + (v - k * u) * e
    s = np.linspace(0.0, tail, tail_points)
    after = c1 + xi * (k * u_b * s + tau * -np.expm1(-s / tau) * (v1 - k * u_b) - v_f * s)
    return max(float(hold.max()), float(after.max()))


def test_braking_bound_covers_every_plant_of_the_box():
    """The prototype's bound is >= the largest c of every plant of the box (a 6 x 6 grid and the
    corners), for random states, boxes and inputs, and it is non-decreasing in u."""
    import numpy as np

    params = CONFIG.controller_params("predictive")
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(150):
        tau_lo, tau_hi = np.sort(rng.uniform(0.05, 0.5, 2))
        k_lo, k_hi = np.sort(rng.uniform(0.8, 2.0, 2))
        v_f = rng.uniform(0.05, 0.3)
        v = rng.uniform(0.0, 0.8)
        c = rng.uniform(-1.0, 0.0)
        box = (tau_lo, tau_hi, k_lo, k_hi)
        us = np.sort(rng.uniform(params.u_min, params.u_max, 4))
        bounds_u = [bounds.braking_excess(u, c, v, v_f, box, params) for u in us]
        assert all(a <= b + 1e-12 for a, b in zip(bounds_u, bounds_u[1:]))
        for u, bound_u in zip(us, bounds_u):
            for tau in np.linspace(tau_lo, tau_hi, 6):
                for k in np.linspace(k_lo, k_hi, 6):
                    assert _largest_c(u, c, v, v_f, tau, k, params) <= bound_u + 1e-9
                    checked += 1
    assert checked == 150 * 4 * 36


def test_braking_prototype_keeps_the_gap_on_the_family():
    params = CONFIG.controller_params("predictive")
    for plant in range(3):
        scenario = draw_scenario(CONFIG, plant)
        J, largest_c = bounds.run_braking(scenario, params)
        assert largest_c <= 0.0
        assert J > 0.0
