"""What the `real` preset's told bounds cost a filter that knows its plant (docs/realism.md, "What the
cost is made of").

    python research/told_bounds_cost.py 100 ideal                      # the preset, told the plant
    python research/told_bounds_cost.py 100 ideal input_delay_hi=0.0 odom_latency_max=0.0 tau2_max=0.0

`safefilter study`'s runs (seed 0, noise 2 mm / 2 mm/s, `--model-is-plant --box-is-plant`) of the
first ``PLANTS`` plants under the listed conditions, with the preset's fields overridden by
``NAME=VALUE``, which the study's flags cannot do. Prints per condition the runs falsified at the end
and those recovered, the median / p90 of `J_act/J*` and of `J_act/J_floor`, and the largest `c`.
"""

import ast
import sys

from safefilter.cruise.presets import preset
from safefilter.tools.study import StudyConfig, run_study, summarise


def main(argv):
    plants, conditions = int(argv[0]), tuple(argv[1].split(","))
    overrides = {name: ast.literal_eval(value) for name, value in (kv.split("=", 1) for kv in argv[2:])}
    params, mode = preset("real", **overrides)
    config = StudyConfig(plants=plants, v_noise=0.002, p_noise=0.002, model=None, box_is_plant=True, modes=(mode,),
                         nominals=(params.nominal,), params=params, conditions=conditions)
    for law, s in summarise(run_study(config, jobs=2)).items():
        print(f"{law:40s} falsified {s['falsified']}/{s['runs']} recovered {s['recovered']}/{s['runs']}  "
              f"J/J* {s['median']:.3f} / {s['p90']:.3f}  J/J_floor {s['floor_median']:.3f} / {s['floor_p90']:.3f}  "
              f"largest c {s['max_c_between']:+.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])
