"""Measure the adaptive mode's targets (issue 10; docs/design.md, section 8) and print them.

    python research/adaptive_targets.py [--plants 1000] [--family 60]

Safety over many plants of the prior box (true c at every sample and at 20
points inside every hold), the learning width on the paper plant, the cost
against the true-plant rows and against the true optimum J* on the random
family, and the falsification delay. The same figures are asserted by
tests/cruise/test_adaptive.py; this script prints them (about a minute).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from safefilter import PAPER, FrontCar, Scenario
from safefilter.names import RELAXED
from safefilter.tools.optimum import true_optimum
from safefilter.cruise.plant import zoh_step
from safefilter.tools.simulation import simulate

PRIOR = dict(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0)
NOISE = dict(v_noise_bound=0.002, p_noise_bound=0.002)
BASE = PAPER.params.replace(**PRIOR, **NOISE, u_min=0.0, u_max=0.4, sampling="exact")


def front_position(front, t):
    if front.profile == "constant":
        return front.p0 + front.v0 * t
    tb, d, v0 = front.t_brake, front.decel, front.v0
    s = np.clip(t - tb, 0.0, v0 / d)
    return front.p0 + v0 * np.minimum(t, tb) + v0 * s - 0.5 * d * s * s


def safety(n_plants: int) -> None:
    rng = np.random.default_rng(2026)
    worst, relaxed = -math.inf, {"constant": 0, "braking": 0}
    ticks = {"constant": 0, "braking": 0}
    excluded = falsified = 0
    sigma = np.arange(1, 21) / 21 * BASE.dt
    for i in range(n_plants):
        profile = "braking" if i % 2 else "constant"
        front = FrontCar(profile=profile, p0=rng.uniform(2.5, 6.0), v0=rng.uniform(0.05, 0.3),
                         t_brake=rng.uniform(1.0, 10.0), decel=rng.uniform(0.05, 0.5))
        sc = Scenario(params=BASE, tau_hat=rng.uniform(0.05, 0.5), k_hat=rng.uniform(0.8, 2.0), v0=0.5, front=front,
                      v_noise=0.002, p_noise=0.002, seed=i)
        tr = simulate(sc, mode="adaptive")
        pos, _ = zoh_step(tr.p[:-1, None], tr.v[:-1, None], tr.u[:, None], sigma[None, :], sc.tau_hat, sc.k_hat)
        c_in = BASE.delta - BASE.xi * (front_position(front, tr.t[:-1, None] + sigma[None, :]) - pos)
        worst = max(worst, float(c_in.max()), tr.max_c)
        b = tr.box
        inside = (b[:, 0] <= sc.tau_hat) & (sc.tau_hat <= b[:, 1]) & (b[:, 2] <= sc.k_hat) & (sc.k_hat <= b[:, 3])
        excluded += not np.all(inside)
        falsified += tr.falsified
        relaxed[profile] += int(np.sum(tr.status == RELAXED))
        ticks[profile] += len(tr.u)
    print(f"safety, {n_plants} plants: largest true c {worst:.3e} m; plant excluded in {excluded} runs; "
          f"falsified {falsified}; RELAXED ticks: constant {relaxed['constant']}/{ticks['constant']}, "
          f"braking {relaxed['braking']}/{ticks['braking']}")


def learning() -> None:
    for front_speed in (0.1, 0.2):
        widths = []
        for seed in range(10):
            params = PAPER.params.replace(**PRIOR, **NOISE, sampling="exact")
            sc = PAPER.replace(params=params, v_noise=0.002, p_noise=0.002, seed=seed,
                               front=FrontCar(p0=4.0, v0=front_speed))
            b = simulate(sc, mode="adaptive").box[49]
            widths.append((b[1] - b[0], b[3] - b[2]))
        w = np.array(widths)
        print(f"learning, paper plant, front {front_speed} m/s, box after 5 s (10 seeds): k width max {w[:, 1].max():.4f}; "
              f"tau width median {np.median(w[:, 0]):.4f}, max {w[:, 0].max():.4f}")


def cost_true_rows() -> None:
    for noise in (0.0, 0.002):
        params = PAPER.params.replace(**PRIOR, sampling="exact", v_noise_bound=noise, p_noise_bound=noise)
        sc = PAPER.replace(params=params, v_noise=noise, p_noise=noise, seed=0, front=FrontCar(p0=4.0, v0=0.2))
        learned = simulate(sc, mode="adaptive").J_act
        known = simulate(sc, mode="hocbf", controller=(sc.tau_hat, sc.k_hat)).J_act
        print(f"cost, paper U, front 0.2 m/s, noise {noise}: J(adaptive) {learned:.5f} vs J(true-plant rows) "
              f"{known:.5f}: {100 * (learned / known - 1):+.3f} %")


def cost_family(n: int) -> None:
    rng = np.random.default_rng(0)
    params = BASE.replace(v_noise_bound=0.0, p_noise_bound=0.0)
    runs = {"adaptive exact": [], "robust continuous": [], "true-plant exact rows": []}
    for _ in range(n):
        front = FrontCar(profile="constant", p0=rng.uniform(2.5, 6.0), v0=rng.uniform(0.05, 0.3))
        sc = Scenario(params=params, tau_hat=rng.uniform(0.05, 0.5), k_hat=rng.uniform(0.8, 2.0), v0=0.5, front=front)
        J = true_optimum(sc).J
        runs["adaptive exact"].append(simulate(sc, mode="adaptive").J_act / J)
        runs["robust continuous"].append(simulate(sc, mode="robust", params=params.replace(sampling="continuous")).J_act / J)
        runs["true-plant exact rows"].append(simulate(sc, mode="hocbf", controller=(sc.tau_hat, sc.k_hat)).J_act / J)
    for name, r in runs.items():
        print(f"cost, random family ({n}): {name}: J/J* median {np.median(r):.3f}, p90 {np.percentile(r, 90):.3f}")


def falsification() -> None:
    """The tick from which the rows had no set (the model falsified), with the strict rule
    (falsify_after = 1) and the default (outliers dropped until 3 inconsistent samples)."""
    for falsify_after in (1, BASE.falsify_after):
        for plant in ((0.1, 3.0), (2.0, 1.4)):
            delays = []
            for seed in range(10):
                sc = PAPER.replace(params=BASE.replace(falsify_after=falsify_after), tau_hat=plant[0], k_hat=plant[1],
                                   v_noise=0.002, p_noise=0.002, seed=seed, front=FrontCar(p0=6.0, v0=0.3))
                tr = simulate(sc, mode="adaptive")
                flagged = np.flatnonzero(np.isnan(tr.box[:, 0]))
                delays.append(int(flagged[0]) if flagged.size else None)
            print(f"falsification, falsify_after {falsify_after}, plant (tau, k) = {plant}: flagged at tick {delays} "
                  "(10 seeds)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=1000)
    ap.add_argument("--family", type=int, default=60)
    args = ap.parse_args()
    safety(args.plants)
    learning()
    cost_true_rows()
    cost_family(args.family)
    falsification()


if __name__ == "__main__":
    main()
