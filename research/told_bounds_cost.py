"""What the `real` preset's told bounds cost a filter that knows its plant (docs/realism.md, "What the
cost is made of").

    python research/told_bounds_cost.py 100 ideal                      # the preset, told the plant
    python research/told_bounds_cost.py 100 ideal input_delay_hi=0.0 odom_latency_max=0.0 tau2_max=0.0

The first ``PLANTS`` plants of `safefilter study`'s family (seed 0, noise 2 mm / 2 mm/s) under the
listed conditions, each run told its own plant (the model and a point box, as `--model-is-plant
--box-is-plant`), with the preset's fields overridden by ``NAME=VALUE``. Prints per condition the runs
falsified or recovered, the median / p90 of `J_act/J*` and of `J_act/J_floor`, and the largest `c`.
"""

import ast
import sys
from multiprocessing import get_context

import numpy as np

from safefilter.cruise.presets import preset
from safefilter.tools.optimum import true_optimum
from safefilter.tools.simulation import simulate
from safefilter.tools.study import StudyConfig, _braking_floor, draw_scenario


def _config(overrides, condition):
    params, mode = preset("real", **overrides)
    return StudyConfig(plants=1, v_noise=0.002, p_noise=0.002, model=None, box_is_plant=True, modes=(mode,),
                       nominals=(params.nominal,), params=params, conditions=(condition,)), mode


def _run(args):
    i, condition, overrides = args
    config, mode = _config(overrides, condition)
    scenario = draw_scenario(config, i, condition)
    params = config.controller_params(config.params.nominal, (scenario.tau_hat, scenario.k_hat), mode)
    trajectory = simulate(scenario, mode=mode, params=params)
    floor = _braking_floor(scenario, params.front_decel_max)
    return (condition, bool(trajectory.falsified) or trajectory.recoveries > 0,
            trajectory.J_act / true_optimum(scenario).J, trajectory.J_act / floor, trajectory.max_c_between)


def main(argv):
    plants, conditions = int(argv[0]), argv[1].split(",")
    overrides = {name: ast.literal_eval(value) for name, value in (kv.split("=", 1) for kv in argv[2:])}
    with get_context("spawn").Pool(2) as pool:
        results = pool.map(_run, [(i, c, overrides) for c in conditions for i in range(plants)], chunksize=4)
    for condition in conditions:
        mine = [r for r in results if r[0] == condition]
        ratio, floor = np.array([r[2] for r in mine]), np.array([r[3] for r in mine])
        print(f"{condition:18s} falsified or recovered {sum(r[1] for r in mine)}/{len(mine)}  "
              f"J/J* {np.median(ratio):.3f} / {np.percentile(ratio, 90):.3f}  "
              f"J/J_floor {np.nanmedian(floor):.3f} / {np.nanpercentile(floor, 90):.3f}  "
              f"largest c {max(r[4] for r in mine):+.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])
