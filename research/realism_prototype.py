"""The prototype of the real robot's rows (tests/cruise/realism_oracle.py) against today's filters on
the study's family under each real-robot condition, a pushy nominal (u_max every tick), the front
braking to a stop at front_decel (docs/design.md, section 10.5).

    python research/realism_prototype.py --plants 10
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safefilter.cruise.params import CruiseParams  # noqa: E402
from safefilter.tools.simulation import simulate, simulate_law  # noqa: E402
from safefilter.tools.study import CONDITIONS, StudyConfig, draw_scenario  # noqa: E402
from tests.cruise.realism_oracle import RealRows  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", type=int, default=10)
    args = ap.parse_args(argv)
    params = CruiseParams(sampling="exact", alpha1=30.0, T=20.0)
    config = StudyConfig(plants=args.plants, params=params, v_noise=0.002, p_noise=0.002)
    cp = config.controller_params("receding")
    print("| condition (front braking 0.3-1.5 m/s^2, u_max pushed) | law | runs with c > 0 (20 points per hold) | largest c [m] | runs ending > 1 cm short of the stopped front |")
    print("|---|---|---|---|---|")
    for condition in CONDITIONS[1:]:
        found = {"prototype": [], "robust": [], "hocbf": []}
        for i in range(args.plants):
            sc = draw_scenario(config, i, condition)
            if not condition.startswith("front_braking"):
                sc = sc.replace(front=draw_scenario(config, i, "front_braking").front)
            law = RealRows(cp, tau2_max=0.05, delay=(0.0, 0.1), front_decel_max=1.5, v0=sc.v0)
            found["prototype"].append(simulate_law(sc, law, cp))
            for mode in ("robust", "hocbf"):
                found[mode].append(simulate(sc, mode=mode, params=cp, command=cp.u_max))
        for name, runs in found.items():
            crossing = sum(tr.max_c_between > 0.0 for tr in runs)
            short = sum(tr.c[-1] < -0.01 for tr in runs)
            worst = max(tr.max_c_between for tr in runs)
            print(f"| {condition} | {name} | {crossing}/{len(runs)} | {worst:+.4f} | {short}/{len(runs)} |")


if __name__ == "__main__":
    main()
