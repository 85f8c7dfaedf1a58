"""Accuracy for n=6, m=8: largest row/bound violation and distance to daqp's (and the core's) answer.

    python bench/accuracy.py OUT.json [instances]
"""

from __future__ import annotations

import json
import sys

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from _common import instance
from safefilter.core import project
from safefilter.qp import OSQP_SETTINGS


def violation(G, h, lb, ub, u):
    return float(max(np.max(G @ u - h, initial=0.0), np.max(u - ub, initial=0.0), np.max(lb - u, initial=0.0), 0.0))


def solve_daqp(u_nom, lb, ub, G, h):
    n = u_nom.shape[0]
    x, _, flag, _ = daqp.solve(np.eye(n), -u_nom, G, np.concatenate([ub, h]),
                               np.concatenate([lb, np.full(h.shape[0], -1e30)]), np.zeros(n + h.shape[0], np.int32))
    return np.asarray(x), flag == 1


def solve_osqp(settings):
    def f(u_nom, lb, ub, G, h):
        n, m = u_nom.shape[0], G.shape[0]
        s = osqp.OSQP()
        s.setup(P=sp.csc_matrix(np.eye(n)), q=-u_nom, A=sp.csc_matrix(np.vstack([G, np.eye(n)])),
                l=np.concatenate([np.full(m, -np.inf), lb]), u=np.concatenate([h, ub]), **settings)
        r = s.solve()
        return np.asarray(r.x), r.info.status_val == osqp.SolverStatus.OSQP_SOLVED
    return f


def solve_core(u_nom, lb, ub, G, h):
    u, status, _ = project(u_nom, lb, ub, G, h)
    return u, status == 0


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    out, count = argv[0], int(argv[1]) if len(argv) > 1 else 300
    solvers = {"daqp.solve": solve_daqp, "OSQP default": solve_osqp(dict(verbose=False)),
               "OSQP tight (OSQP_SETTINGS)": solve_osqp(OSQP_SETTINGS), "core (safefilter.core.project)": solve_core}
    res = {k: dict(max_violation=0.0, max_dist_daqp=0.0, max_dist_core=0.0, not_optimal=0) for k in solvers}
    for seed in range(count):
        prob = instance(6, 8, seed=1000 + seed)
        ref, _ = solve_daqp(*prob)
        core, _ = solve_core(*prob)
        for name, fn in solvers.items():
            u, ok = fn(*prob)
            r = res[name]
            r["max_violation"] = max(r["max_violation"], violation(prob[3], prob[4], prob[1], prob[2], u))
            r["max_dist_daqp"] = max(r["max_dist_daqp"], float(np.max(np.abs(u - ref))))
            r["max_dist_core"] = max(r["max_dist_core"], float(np.max(np.abs(u - core))))
            r["not_optimal"] += int(not ok)
    json.dump(dict(instances=count, solvers=res), open(out, "w"), indent=1)
    for k, v in res.items():
        print(k, v)


if __name__ == "__main__":
    main()
