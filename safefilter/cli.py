"""Command line: ``safefilter {paper, compare, study, identify, node, limo-sim, plot}``.

``paper``    the paper's two runs (Sec. V): the switching law with the plant's
             parameters ("opt", controller (0.1, 1.4)) and with the model's
             ("mb", controller (0.3, 1.2)), on the plant (0.1, 1.4). Writes
             ``paper.csv``, ``control_inputs.png`` and ``positions.png``.
``compare``  the paper law vs ``hocbf`` vs ``robust`` on the paper scenario and
             on feasible variants, against the true optimum ``J*``
             (:mod:`safefilter.tools.optimum`). Writes ``compare.csv`` and ``compare.md``.
``study``    every law on random plants against each one's ``J*``
             (:mod:`safefilter.tools.study`). Writes ``study.csv`` and ``study.png``.
``identify`` the ego plant ``(tau, k)`` from a bag or a ``limo-sim`` log
             (:mod:`safefilter.tools.identify`): writes ``identified.yaml`` and
             ``identification.png``.
``node``, ``limo-sim``, ``plot``  the ROS 2 tools; their own flags pass through.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys

import numpy as np

from safefilter.names import SAMPLINGS
from safefilter.cruise.params import PAPER, CruiseParams, FrontCar, Scenario
from safefilter.parameters import parameter_specs

__all__ = ["main", "paper_runs", "compare_rows", "COMPARE_PARAMS", "compare_scenarios"]

#: The paper's two controllers: (tau, k) of the "optimal" run (the plant's) and of the model-based run.
CONTROLLER_OPT = (0.1, 1.4)
CONTROLLER_MB = (0.3, 1.2)

#: Filter parameters of ``compare`` for ``hocbf``/``robust``: HOCBF gains 0.3 1/s and the
#: robust box [0.1, 0.3] x [1.2, 1.4], the smallest box holding both the model (0.3, 1.2) and
#: the plant (0.1, 1.4). The gains are continuous-time; at dt = 0.1 s larger gains
#: (alpha >= 1) let the sampled c overshoot by ~1e-4 m between re-evaluations.
COMPARE_PARAMS = dict(alpha1=0.3, alpha2=0.3, tau_lo=0.1, tau_hi=0.3, k_lo=1.2, k_hi=1.4)

_CSV_COLUMNS = ("t", "u_opt", "u_mb", "p_opt", "p_mb", "p_front", "c_opt", "c_mb")


def paper_runs(scenario: Scenario = PAPER):
    """The paper's two closed-loop runs: ``(traj_opt, traj_mb)`` in ``paper`` mode."""
    from safefilter.tools.simulation import simulate

    return (
        simulate(scenario, mode="paper", controller=CONTROLLER_OPT),
        simulate(scenario, mode="paper", controller=CONTROLLER_MB),
    )


def _write_paper_csv(path, opt, mb):
    n = len(opt.u)
    # u is held over [t_i, t_i + dt); no command is issued at the final sample t_N = T.
    u_opt = np.append(opt.u, np.nan)
    u_mb = np.append(mb.u, np.nan)
    cols = (opt.t, u_opt, u_mb, opt.p, mb.p, opt.p_f, opt.c, mb.c)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(_CSV_COLUMNS)
        for i in range(n + 1):
            w.writerow([repr(float(col[i])) for col in cols])


def _cmd_paper(args) -> int:
    from safefilter.tools import figures
    from safefilter.core import RELAXED
    from safefilter.tools.optimum import true_optimum

    os.makedirs(args.out, exist_ok=True)
    opt, mb = paper_runs(PAPER)
    cp = PAPER.params
    _write_paper_csv(os.path.join(args.out, "paper.csv"), opt, mb)
    figures.control_inputs(opt.t, opt.u, mb.u, cp.u_min, cp.u_max, os.path.join(args.out, "control_inputs.png"))
    figures.positions(opt.t, opt.p, mb.p, opt.p_f, cp.delta, cp.xi, os.path.join(args.out, "positions.png"))
    star = true_optimum(PAPER)

    same = float(np.mean(opt.u == mb.u))
    print(f"paper experiment: plant (tau_hat, k_hat) = ({PAPER.tau_hat}, {PAPER.k_hat}), "
          f"{len(opt.u)} ticks of dt = {cp.dt} s, U = [{cp.u_min}, {cp.u_max}]")
    for name, tr in (("opt", opt), ("mb", mb)):
        t_sw = tr.first_tick(tr.c >= 0.0)
        sw = "never" if t_sw is None else f"{t_sw:.2f} s"
        print(f"  {name:3s} controller (tau, k) = {tr.controller}: switch at {sw}, "
              f"largest c = {tr.max_c:+.4f} m, final gap p_f - p = {tr.final_gap:.4f} m "
              f"(safe gap delta/xi = {cp.delta / cp.xi:g} m), "
              f"RELAXED ticks = {int(np.count_nonzero(tr.status == RELAXED))}, J_act = {tr.J_act:.4f}")
    print(f"  u_opt == u_mb on {100.0 * same:.1f}% of the ticks")
    worst = max(opt.max_c, mb.max_c)
    if worst > 0.0:
        print(f"  the paper law violates its own constraint c <= 0: by up to {worst:.3f} m "
              f"(k_hat*u_min = {PAPER.k_hat * cp.u_min:g} m/s > v_f = {PAPER.front.v0:g} m/s after the switch)")
    verdict = "feasible" if star.feasible else "INFEASIBLE (least-violation optimum)"
    print(f"  true optimum over the horizon (OSQP {star.status}): {verdict}, J* = {star.J:.4f}, "
          f"largest c = {star.max_violation:+.2e} m")
    # the same numbers through our filter: the model (0.3, 1.2) and a box that holds the plant
    from safefilter.tools.simulation import simulate

    ours = simulate(PAPER, mode="robust", controller=CONTROLLER_MB, params=cp.replace(**COMPARE_PARAMS))
    print(f"  safefilter robust (model {CONTROLLER_MB}, box tau in [{COMPARE_PARAMS['tau_lo']}, "
          f"{COMPARE_PARAMS['tau_hi']}], k in [{COMPARE_PARAMS['k_lo']}, {COMPARE_PARAMS['k_hi']}], "
          f"alpha1 = alpha2 = {COMPARE_PARAMS['alpha1']}): largest c = {ours.max_c:+.4f} m, "
          f"final gap {ours.final_gap:.4f} m, RELAXED ticks = {int(np.count_nonzero(ours.status == RELAXED))}, "
          f"J_act/J* = {ours.J_act / star.J:.3f}")
    print(f"wrote {os.path.join(args.out, 'paper.csv')}, control_inputs.png, positions.png")
    return 0


def compare_scenarios() -> list[tuple[str, Scenario]]:
    """The ``compare`` scenarios: the paper's, then variants with ``u_min = 0`` (the filter can stop)."""
    feas = PAPER.params.replace(u_min=0.0)
    return [
        ("paper", PAPER),
        ("u_min=0", PAPER.replace(params=feas, name="u_min=0")),
        ("braking", PAPER.replace(params=feas, front=FrontCar(profile="braking", t_brake=5.0, decel=0.1),
                                  name="braking")),
        ("stop_and_go", PAPER.replace(params=feas, front=FrontCar(profile="stop_and_go", t_brake=5.0, decel=0.1,
                                                                   stop_duration=2.0), name="stop_and_go")),
    ]


def compare_rows(scenarios=None, backend: str = "numba") -> list[dict]:
    """One row per (scenario, law): largest c, samples with c > 0, RELAXED ticks, J_act, J*, J_act/J*."""
    from safefilter.core import RELAXED
    from safefilter.tools.optimum import true_optimum
    from safefilter.tools.simulation import simulate

    rows = []
    for name, sc in scenarios or compare_scenarios():
        star = true_optimum(sc)
        laws = [
            ("paper-opt", dict(mode="paper", controller=CONTROLLER_OPT)),
            ("paper-mb", dict(mode="paper", controller=CONTROLLER_MB)),
            ("hocbf", dict(mode="hocbf", controller=CONTROLLER_MB, params=sc.params.replace(**COMPARE_PARAMS))),
            ("robust", dict(mode="robust", controller=CONTROLLER_MB, params=sc.params.replace(**COMPARE_PARAMS))),
        ]
        for law, kw in laws:
            tr = simulate(sc, backend=backend, **kw)
            rows.append(dict(
                scenario=name,
                law=law,
                max_c=tr.max_c,
                n_c_pos=tr.n_violations,
                n_relaxed=int(np.count_nonzero(tr.status == RELAXED)),
                J_act=tr.J_act,
                J_star=star.J,
                J_ratio=tr.J_act / star.J if star.J > 0 else math.nan,
                optimum_feasible=star.feasible,
            ))
    return rows


def _fmt(row):
    return [row["scenario"], row["law"], f"{row['max_c']:+.4f}", str(row["n_c_pos"]), str(row["n_relaxed"]),
            f"{row['J_act']:.4f}", f"{row['J_star']:.4f}", f"{row['J_ratio']:.3f}",
            "yes" if row["optimum_feasible"] else "no"]


_HEADER = ["scenario", "law", "max c [m]", "samples c>0", "RELAXED ticks", "J_act", "J*", "J_act/J*",
           "J* feasible"]


def _cmd_compare(args) -> int:
    os.makedirs(args.out, exist_ok=True)
    rows = compare_rows(backend=args.backend)
    with open(os.path.join(args.out, "compare.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = ["| " + " | ".join(_HEADER) + " |", "|" + "---|" * len(_HEADER)]
    lines += ["| " + " | ".join(_fmt(r)) + " |" for r in rows]
    md = "\n".join(lines) + "\n"
    with open(os.path.join(args.out, "compare.md"), "w") as fh:
        fh.write(md)
    print(f"hocbf/robust: model (tau, k) = {CONTROLLER_MB}, alpha1 = alpha2 = {COMPARE_PARAMS['alpha1']}, "
          f"robust box tau in [{COMPARE_PARAMS['tau_lo']}, {COMPARE_PARAMS['tau_hi']}], "
          f"k in [{COMPARE_PARAMS['k_lo']}, {COMPARE_PARAMS['k_hi']}]; plant ({PAPER.tau_hat}, {PAPER.k_hat})")
    print(md, end="")
    print(f"wrote {os.path.join(args.out, 'compare.csv')}, compare.md")
    return 0


def _cmd_study(args) -> int:
    from safefilter.cruise.params import CruiseParams
    from safefilter.tools.study import StudyConfig, config_text, run_study, summarise, write_outputs

    try:
        config = StudyConfig(
            plants=args.plants, seed=args.seed, tau_range=tuple(args.tau_range), k_range=tuple(args.k_range),
            front_speed=tuple(args.front_speed), front_gap=tuple(args.front_gap), u_min=args.u_min,
            u_max=args.u_max, v0=args.v0, model=None if args.model_is_plant else tuple(args.model), v_noise=args.v_noise, p_noise=args.p_noise,
            modes=args.modes, nominals=args.nominals,
            params=CruiseParams(sampling=args.sampling, alpha1=args.gains[0], alpha2=args.gains[1],
                                horizon=args.horizon, block=args.block, graded_blocks=args.graded_blocks,
                                horizon_rows=args.horizon_rows, horizon_margin=args.horizon_margin,
                                horizon_caution=args.horizon_caution, invariant=args.invariant),
        )
        rows = run_study(config, jobs=args.jobs)
    except ValueError as exc:
        print(f"safefilter study: {exc}", file=sys.stderr)
        return 2
    csv_path, png_path = write_outputs(rows, args.out)
    print(f"study: {config_text(config)}")
    print(f"{'law':24s} {'median J/J*':>12s} {'90th pct':>9s} {'largest c [m]':>14s} {'runs c>0':>9s} "
          f"{'RELAXED ticks':>14s} {'horizon fallbacks':>18s} {'braking fallbacks':>18s}")
    for law, s in summarise(rows).items():
        print(f"{law:24s} {s['median']:12.3f} {s['p90']:9.3f} {s['max_c']:+14.4f} "
              f"{s['runs_violating']:>4d}/{s['runs']:<4d} {s['relaxed_ticks']:14d} {s['horizon_fallbacks']:18d} {s['braking_fallbacks']:18d}")
    print(f"wrote {csv_path}, {png_path}")
    return 0


_DELEGATED = {
    "node": ("safefilter.ros.node", "main", "the ROS 2 safety_filter node"),
    "limo-sim": ("safefilter.ros.limo_sim", "main", "the ROS 2 LIMO plant and front-car emulator"),
    "plot": ("safefilter.ros.bag", "plot_main", "the paper's figures from a rosbag"),
    "identify": ("safefilter.tools.identify", "main", "the plant (tau, k) from a rosbag or a limo-sim log"),
}


def _delegate(command: str, rest: list[str]) -> int:
    """Import the ROS tool only now (rclpy is an optional extra) and hand it its own argv."""
    from importlib import import_module

    module, func, _ = _DELEGATED[command]
    try:
        target = getattr(import_module(module), func)
    except ImportError as exc:
        print(f"safefilter: {module} is not available ({exc}); install the 'ros' extra", file=sys.stderr)
        return 2
    rc = target(list(rest))
    return 0 if rc is None else int(rc)


def _cmd_obstacle_study(args) -> int:
    from safefilter.obstacle.study import main as obstacle_study

    return obstacle_study(args)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="safefilter", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("paper", help="the paper's two runs: CSV and the two figures")
    p.add_argument("--out", required=True, help="output directory (created)")
    p.set_defaults(func=_cmd_paper)
    p = sub.add_parser("compare", help="paper law vs hocbf vs robust vs the true optimum")
    p.add_argument("--out", required=True, help="output directory (created)")
    p.add_argument("--backend", choices=("numba", "osqp"), default="numba")
    p.set_defaults(func=_cmd_compare)
    p = sub.add_parser("study", help="every law on random plants against each one's true optimum J*")
    p.add_argument("--plants", type=int, default=60, help="number of random scenarios (default 60)")
    p.add_argument("--out", required=True, help="output directory (created)")
    p.add_argument("--seed", type=int, default=0, help="study seed; plant i uses default_rng([seed, i])")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--tau-range", type=float, nargs=2, default=(0.05, 0.5), metavar=("LO", "HI"),
                   help="plant lag tau [s], also the robust/adaptive box")
    p.add_argument("--k-range", type=float, nargs=2, default=(0.8, 2.0), metavar=("LO", "HI"),
                   help="plant gain k, also the robust/adaptive box")
    p.add_argument("--front-speed", type=float, nargs=2, default=(0.05, 0.3), metavar=("LO", "HI"),
                   help="constant front-car speed [m/s]")
    p.add_argument("--front-gap", type=float, nargs=2, default=(2.5, 6.0), metavar=("LO", "HI"),
                   help="front car's start ahead of the ego [m]")
    p.add_argument("--u-min", type=float, default=0.0)
    p.add_argument("--u-max", type=float, default=0.4)
    p.add_argument("--v0", type=float, default=0.5, help="ego's initial speed [m/s]")
    p.add_argument("--model", type=float, nargs=2, default=(0.3, 1.2), metavar=("TAU", "K"),
                   help="the controller's model")
    p.add_argument("--model-is-plant", action="store_true",
                   help="give each run its plant as the model (the nominal law's ceiling)")
    p.add_argument("--v-noise", type=float, default=0.0, help="speed measurement noise bound [m/s]")
    p.add_argument("--p-noise", type=float, default=0.0, help="position measurement noise bound [m]")
    p.add_argument("--sampling", choices=SAMPLINGS, default=SAMPLINGS[0], help="the safety rows' sampling")
    p.add_argument("--gains", type=float, nargs=2, default=(0.3, 0.3), metavar=("ALPHA1", "ALPHA2"),
                   help="the rows' gains alpha1, alpha2 [1/s]")
    predictive = parameter_specs(CruiseParams)
    for name in ("invariant", "horizon", "block", "graded_blocks", "horizon_rows", "horizon_margin",
                 "horizon_caution"):
        spec = predictive[name]
        kind = {"count": int, "count0": int, "choice": str}.get(spec["check"], float)
        p.add_argument("--" + name.replace("_", "-"), type=kind, default=spec["default"],
                       choices=spec["choices"] or None, help=spec["description"] + f" (default {spec['default']})")
    p.add_argument("--modes", nargs="+", default=None, help="modes to run (default: all)")
    p.add_argument("--nominals", nargs="+", default=None, help="nominal variants to run (default: all)")
    p.set_defaults(func=_cmd_study)
    p = sub.add_parser("obstacle-study", help="the obstacle filter against nav2 collision monitor's models on random worlds")
    p.add_argument("--worlds", type=int, default=4, help="random worlds (default 4); runs = worlds x drivers x layers")
    p.add_argument("--seed", type=int, default=0, help="world i is random_world(default_rng([seed, i]))")
    p.add_argument("--layers", nargs="+", default=None, help="filter approach stop_slowdown none (default: all)")
    p.add_argument("--drivers", nargs="+", default=None, help="goal teleop random (default: all)")
    p.add_argument("--first", type=int, default=0, help="index of the first world (to split a study)")
    p.add_argument("--out", default=None, help="write the runs (CSV, as they finish) and the summary (markdown) here")
    p.add_argument("--summarise", default=None, metavar="RUNS_CSV", help="only summarise the runs of a runs.csv")
    p.set_defaults(func=_cmd_obstacle_study)
    for name, (_, _, help_) in _DELEGATED.items():
        # listed for --help only: main() hands these their argv untouched (argparse
        # REMAINDER would still parse flags such as --ros-args placed first)
        sub.add_parser(name, help=help_ + " (flags pass through)", add_help=False)
    return ap


def main(argv=None) -> int:
    """Entry point of the ``safefilter`` console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in _DELEGATED:
        return _delegate(argv[0], argv[1:])
    args = _parser().parse_args(argv)
    return args.func(args)
