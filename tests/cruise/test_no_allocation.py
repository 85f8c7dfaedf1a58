"""The compiled tick allocates nothing per tick, in every mode and nominal law (numba's NRT allocation counters).

NRT statistics are only kept when ``NUMBA_NRT_STATS=1`` is set before numba is
imported, so the measurement runs in a fresh interpreter.
"""

import json
import os
import subprocess
import sys

SCRIPT = r"""
import json
import math
import numpy as np
from numba.core.runtime import rtsys
from safefilter import PAPER, CruiseFilter
from safefilter.cruise import tick as ck
from safefilter.names import MODES, NOMINAL_VARIANTS, SAMPLINGS

params = PAPER.params.replace(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0, u_min=0.0, v_noise_bound=0.002)
tau, k, dt = 0.1, 1.4, 0.1
a = math.exp(-dt / tau)
rng = np.random.default_rng(0)
out = {}
for mode, nominal in [(mode, "open_loop") for mode in MODES] + [("hocbf", n) for n in NOMINAL_VARIANTS[1:]] \
        + [("adaptive", "predictive")]:
    # the exact rows with either invariant (docs/design.md, sections 4.3 and 4.7)
    for sampling, invariant in [(sampling, "lag") for sampling in SAMPLINGS] + [("exact", "braking")]:
        # a closed-loop run on a plant of the box, so that the adaptive mode learns every tick
        # (a synthetic trajectory would falsify it and time the fallback)
        f = CruiseFilter(params.replace(sampling=sampling, nominal=nominal, invariant=invariant), mode=mode)
        f.reset(0.5)
        mem0 = f._mem.copy()
        n = 5000
        rows = np.empty((6, n))
        p, v, p_f = 0.0, 0.5, 4.0
        for i in range(n):
            v_f = 0.2 + 0.1 * math.sin(0.05 * i * dt)
            rows[:, i] = ((i % 150) * dt, p, v + rng.uniform(-0.002, 0.002), p_f, v_f, 0.0)
            u = ck.tick(f._mem, f._work, *rows[:, i])[0]
            p, v = p + k * u * dt + tau * (1 - a) * (v - k * u), k * u + a * (v - k * u)
            p_f += v_f * dt
        counts = []
        for m in (10, n):
            arrays = [np.ascontiguousarray(x[:m]) for x in rows]
            out_u, out_status = np.zeros(m), np.zeros(m, dtype=np.int64)
            f._mem[:] = mem0
            ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status)  # compiled, warm
            f._mem[:] = mem0
            before = rtsys.get_allocation_stats().alloc
            ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status)
            counts.append(rtsys.get_allocation_stats().alloc - before)
            assert not np.any(out_status == 2), (mode, sampling)  # learning, not falsified
        out[f"{mode}/{sampling}/{invariant}/{nominal}"] = counts
print(json.dumps(out))
"""


def test_run_ticks_allocates_per_call_never_per_tick():
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    done = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    counts = json.loads(done.stdout.strip().splitlines()[-1])
    assert counts, "no mode measured"
    assert "adaptive/exact/braking/predictive" in counts
    for what, (short, long) in counts.items():
        # only the arguments' boxing per call: the same for 10 ticks as for 5000
        assert short == long, (what, short, long)
        assert long <= 10, (what, long)
