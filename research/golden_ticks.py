"""A refactor gate: record the outputs of every tick configuration, and later compare them bit for bit.

    python research/golden_ticks.py save out/before.pkl     # before a change that must not alter a tick
    python research/golden_ticks.py check out/before.pkl    # after it: prints "compared N differ 0"

63 configurations (4 modes x samplings x invariants x 3 nominal laws; `step` and
`filter_command`; the numba and OSQP backends; measurement noise and a NaN tick), 120 ticks each,
closed loop on a fixed plant. It compares the code with itself across a change, so it is a gate
for refactors, not a test of correctness (the recorded file stays out of git).
"""

import math
import pickle
import sys

import numpy as np

from safefilter import CruiseFilter, CruiseParams


def configs():
    for mode in ("paper", "hocbf", "robust", "adaptive"):
        for sampling in ("continuous", "exact"):
            for invariant in ("lag", "braking"):
                if invariant == "braking" and sampling != "exact":
                    continue
                for nominal in ("open_loop", "receding", "predictive"):
                    yield mode, sampling, invariant, nominal

def params_for(mode, sampling, invariant, nominal):
    kw = dict(sampling=sampling, invariant=invariant, nominal=nominal, tau_lo=0.1, tau_hi=0.3, k_lo=1.2, k_hi=1.4,
              v_noise_bound=0.002, p_noise_bound=0.002, falsify_after=3)
    if mode == "adaptive":
        kw.update(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0)
    if nominal == "predictive":
        kw.update(graded_blocks=1, block=16, horizon_rows="rate", horizon_margin=0.0, horizon_caution=1.0, alpha1=30.0 if sampling=="exact" else 0.3)
    return CruiseParams(**kw)

def run(mode, sampling, invariant, nominal, backend):
    P = params_for(mode, sampling, invariant, nominal)
    out = []
    rng = np.random.default_rng(7)
    for front_v in (0.1, 0.3):
        f = CruiseFilter(P, mode=mode, backend=backend)
        f.reset(0.4)
        p, v = 0.0, 0.4
        pf = 3.0
        tau_hat, k_hat = 0.15, 1.3
        for i in range(60):
            s = i * 0.1
            meas = (s, p + rng.uniform(-.002, .002), v + rng.uniform(-.002, .002), pf, front_v, 0.0)
            if i == 25:
                meas = (s, math.nan, v, pf, front_v, 0.0)
            if i % 7 == 3:
                r = f.filter_command(0.4, *meas[1:])
            else:
                r = f.step(*meas)
            out.append(tuple(r) + tuple(f.parameter_box()) + (f.braking_fallbacks, f.horizon_fallbacks, f.model_falsified))
            u = r.u
            a = math.exp(-0.1 / tau_hat)
            p = p + (k_hat * u) * 0.1 + (v - k_hat * u) * tau_hat * (1 - a)
            v = k_hat * u + (v - k_hat * u) * a
            pf += front_v * 0.1
    return out

def main(argv):
    results = {}
    for cfg in configs():
        for backend in ("numba", "osqp"):
            if backend == "osqp" and cfg[3] == "predictive" and cfg[0] != "adaptive":
                continue
            results[cfg + (backend,)] = run(*cfg, backend)
        print(cfg, results[cfg + ("numba",)][-1][:3], flush=True)
    if argv[1] == "save":
        with open(argv[2], "wb") as file:
            pickle.dump(results, file)
        return 0
    with open(argv[2], "rb") as file:
        ref = pickle.load(file)
    bad = 0
    for key, val in ref.items():
        a, b = np.array(val, dtype=float), np.array(results[key], dtype=float)
        if not np.array_equal(a, b, equal_nan=True):
            bad += 1
            print("DIFF", key, np.nanmax(np.abs(a - b)))
    print("compared", len(ref), "differ", bad)
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("save", "check"):
        sys.exit(__doc__)
    sys.exit(main(sys.argv))
