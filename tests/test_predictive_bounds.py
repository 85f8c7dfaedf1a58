"""scripts/predictive_bounds.py: its Python tick is the compiled one, and its floors are the optimum's.

The README's bounds on the predictive nominal (section "The predictive nominal") rest on two
pieces of that script that are not the shipped code: the adaptive tick re-done in Python (to
change the rows' bound) and a dense QP for the optimum with an end condition. These tests hold
them to the shipped code: the Python tick must give the compiled tick's closed loop, and the
dense QP without an end condition must give ``safefilter.optimum.true_optimum``'s ``J*``, with
the end conditions ordered as their feasible sets are nested.
"""

import importlib.util
import pathlib

import pytest

from safefilter.optimum import true_optimum
from safefilter.params import CruiseParams
from safefilter.study import StudyConfig, draw_scenario

_PATH = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "predictive_bounds.py"
_spec = importlib.util.spec_from_file_location("predictive_bounds", _PATH)
bounds = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bounds)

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
