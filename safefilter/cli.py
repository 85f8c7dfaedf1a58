"""Command line: ``safefilter {paper, compare, study, identify, node, limo-sim, obstacle-sim, obstacle-study, plot}``.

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
``obstacle-study`` the 2-D filter against nav2 collision monitor's models on random worlds.
``node``, ``limo-sim``, ``obstacle-sim``, ``plot``  the ROS 2 tools; their own flags pass through.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys

import numpy as np

from safefilter.cruise.params import PAPER, CruiseParams, FrontCar, Scenario
from safefilter.cruise.presets import PRESETS, preset
from safefilter.parameters import parameter_specs
from safefilter.tools.study import CONDITIONS as STUDY_CONDITIONS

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


def preset_on(name: str, params: CruiseParams):
    """``Preset(params, mode)`` of preset ``name`` on a scenario's ``params``: the fields the scenario
    sets (those that differ from the declared defaults) override the preset's."""
    default = CruiseParams()
    given = {f: getattr(params, f) for f in CruiseParams.field_names() if getattr(params, f) != getattr(default, f)}
    return preset(name, **given)


def compare_rows(scenarios=None, backend: str = "numba", presets=()) -> list[dict]:
    """One row per (scenario, law): largest c, samples with c > 0, RELAXED ticks, J_act, J*, J_act/J*.
    ``presets``: names of presets run as extra laws (the model, on the scenario's numbers: :func:`preset_on`)."""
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
        for name_ in presets:
            params, mode = preset_on(name_, sc.params)
            laws.append((f"preset {name_}", dict(mode=mode, controller=CONTROLLER_MB, params=params)))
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
    rows = compare_rows(backend=args.backend, presets=args.preset)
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


def study_params(args) -> tuple[CruiseParams, tuple | None, tuple | None]:
    """The study's controller parameters, modes and nominals from the flags: the preset's (``--preset``)
    or the declared defaults, with every flag given explicitly overriding them."""
    overrides = {name: getattr(args, name) for name in _STUDY_FIELDS if getattr(args, name) is not None}
    if args.gains is not None:
        overrides.update(alpha1=args.gains[0], alpha2=args.gains[1])
    modes, nominals = args.modes, args.nominals
    if args.preset is None:
        return CruiseParams(**overrides), modes, nominals
    params, mode = preset(args.preset, **overrides)
    return params, tuple(modes or (mode,)), tuple(nominals or (params.nominal,))


def _cmd_study(args) -> int:
    from safefilter.tools.study import CONDITIONS, StudyConfig, config_text, run_study, summarise, write_outputs

    try:
        params, modes, nominals = study_params(args)
        config = StudyConfig(
            plants=args.plants, seed=args.seed, tau_range=tuple(args.tau_range), k_range=tuple(args.k_range),
            front_speed=tuple(args.front_speed), front_gap=tuple(args.front_gap), u_min=args.u_min,
            u_max=args.u_max, v0=args.v0, model=None if args.model_is_plant else tuple(args.model),
            box_is_plant=args.box_is_plant, v_noise=args.v_noise, p_noise=args.p_noise,
            modes=modes, nominals=nominals, params=params,
            conditions=CONDITIONS[1:] if args.realism else tuple(args.conditions),
            cmd_delay=tuple(args.cmd_delay), tau2=tuple(args.tau2), odom_latency=tuple(args.odom_latency),
            front_decel=tuple(args.front_decel), odom_jitter=args.odom_jitter,
        )
        if "adaptive" in config.modes and args.sampling == "continuous":
            print("safefilter study: adaptive runs with sampling exact (its guarantee needs it; docs/presets.md)",
                  file=sys.stderr)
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
    if config.conditions != ("ideal",):
        print()
        print(realism_table(summarise(rows)))
    print(f"wrote {csv_path}, {png_path}")
    return 0


def realism_table(summary: dict) -> str:
    """The per-condition table of docs/realism.md (markdown) from :func:`safefilter.tools.study.summarise`."""
    lines = ["| condition, law | runs with c > 0 (samples) | (and 20 points per hold) | largest c [m] | falsified "
             "| recovered | ticks sending the fallback | stuck | J_act/J* median | p90 |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    floor = any(math.isfinite(s.get("floor_median", math.nan)) for s in summary.values())
    if floor:  # told front_decel_max: the cost over the braking floor too
        lines[0] += " J_act/J_floor median | p90 |"
        lines[1] += "---|---|"
    for name, s in summary.items():
        lines.append(f"| {name} | {s['runs_violating']}/{s['runs']} | {s['runs_violating_between']}/{s['runs']} "
                     f"| {s['max_c_between']:+.4f} | {s['falsified']}/{s['runs']} | {s['recovered']}/{s['runs']} "
                     f"| {100.0 * s['fallback_share']:.0f} % "
                     f"| {s['stuck']}/{s['runs']} | {s['median']:.2f} | {s['p90']:.2f} |"
                     + (f" {s['floor_median']:.2f} | {s['floor_p90']:.2f} |" if floor else ""))
    return "\n".join(lines)


#: The CruiseParams fields ``safefilter study`` takes as flags (``--gains`` gives alpha1, alpha2).
_STUDY_FIELDS = ("sampling", "invariant", "horizon", "block", "graded_blocks", "horizon_rows", "horizon_margin",
                 "horizon_caution", "falsify_after", "T",
                 "v_disturbance_bound", "falsify_recovery", "v_disturbance_max", "tick_jitter_max")


_DELEGATED = {
    "node": ("safefilter.ros.node", "main", "the ROS 2 safety_filter node (--preset NAME: the node parameter preset)"),
    "limo-sim": ("safefilter.ros.limo_sim", "main", "the ROS 2 LIMO plant and front-car emulator"),
    "obstacle-sim": ("safefilter.ros.obstacle_sim", "main", "the ROS 2 2-D emulator (a LIMO, its lidar, a world) for obstacle_filter"),
    "plot": ("safefilter.tools.plot", "plot_main", "the paper's figures from a rosbag"),
    "identify": ("safefilter.tools.identify", "main", "the plant (tau, k) from a rosbag or a limo-sim log"),
}


def node_argv(rest: list[str]) -> list[str]:
    """``safefilter node``'s argv for the node: ``--preset NAME`` (before any ``--ros-args``) becomes the
    node parameter ``-p preset:=NAME``; ``ValueError`` for an unknown preset."""
    out, name, i = [], None, 0
    while i < len(rest):
        arg = rest[i]
        if arg == "--ros-args":
            out += rest[i:]
            break
        if arg == "--preset" or arg.startswith("--preset="):
            name = arg.partition("=")[2] if "=" in arg else (rest[i + 1] if i + 1 < len(rest) else "")
            i += 1 if "=" in arg else 2
            continue
        out.append(arg)
        i += 1
    if name is None:
        return out
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {tuple(PRESETS)}, got {name!r}")
    return out + ["--ros-args", "-p", f"preset:={name}"]


def _delegate(command: str, rest: list[str]) -> int:
    """Import the ROS tool only now (rclpy is an optional extra) and hand it its own argv."""
    from importlib import import_module

    if command == "node":
        try:
            rest = node_argv(rest)
        except ValueError as exc:
            print(f"safefilter node: {exc}", file=sys.stderr)
            return 2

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
    p.add_argument("--preset", choices=tuple(PRESETS), action="append", default=[],
                   help="also run this preset (docs/presets.md) on every scenario, with the model (0.3, 1.2); repeatable")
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
    p.add_argument("--box-is-plant", action="store_true",
                   help="the robust/adaptive box is each run's plant, a point (with --model-is-plant: the filter "
                   "told the true plant; docs/realism.md, what the cost is made of)")
    p.add_argument("--v-noise", type=float, default=0.0, help="speed measurement noise bound [m/s]")
    p.add_argument("--p-noise", type=float, default=0.0, help="position measurement noise bound [m]")
    p.add_argument("--preset", choices=tuple(PRESETS), default=None,
                   help="a recommended setup (docs/presets.md): its mode, nominal and parameters; the flags below "
                   "override it")
    specs = parameter_specs(CruiseParams)
    p.add_argument("--gains", type=float, nargs=2, default=None, metavar=("ALPHA1", "ALPHA2"),
                   help=f"the rows' gains alpha1, alpha2 [1/s] (default: the preset's, else "
                   f"{specs['alpha1']['default']} {specs['alpha2']['default']})")
    for name in _STUDY_FIELDS:
        spec = specs[name]
        kind = {"count": int, "count0": int, "choice": str}.get(spec["check"], float)
        extra = "; adaptive always runs with exact" if name == "sampling" else ""
        p.add_argument("--" + name.replace("_", "-"), type=kind, default=None, choices=spec["choices"] or None,
                       help=spec["description"] + f" (default: the preset's, else {spec['default']}{extra})")
    p.add_argument("--modes", nargs="+", default=None, help="modes to run (default: all)")
    p.add_argument("--nominals", nargs="+", default=None, help="nominal variants to run (default: all)")
    p.add_argument("--conditions", nargs="+", default=["ideal"], choices=STUDY_CONDITIONS,
                   help="the real robot's conditions, each run of a plant under each (docs/realism.md; default ideal)")
    p.add_argument("--realism", action="store_true", help="every real-robot condition (all of --conditions but ideal)")
    for flag, default, what in (("--cmd-delay", (0.02, 0.1), "command_delay: the command delay [s]"),
                                ("--tau2", (0.01, 0.05), "second_pole: the plant's second time constant [s]"),
                                ("--odom-latency", (0.02, 0.06), "odometry_latency: the age of the odometry at the tick [s]"),
                                ("--front-decel", (0.3, 1.5), "front_braking*: the front's braking to a stop [m/s^2]")):
        p.add_argument(flag, type=float, nargs=2, default=default, metavar=("LO", "HI"), help=what)
    p.add_argument("--odom-jitter", type=float, default=0.0,
                   help="every condition: each odometry message up to this much older, uniformly [s] (a timer's "
                   "jitter: two ticks' ages differ)")
    p.set_defaults(func=_cmd_study)
    p = sub.add_parser("obstacle-study", help="the obstacle filter against nav2 collision monitor's models on random worlds")
    p.add_argument("--worlds", type=int, default=4, help="random worlds (default 4); runs = worlds x drivers x layers")
    p.add_argument("--seed", type=int, default=0, help="world i is random_world(default_rng([seed, i]))")
    p.add_argument("--layers", nargs="+", default=None, help="filter approach stop_slowdown none (default: all)")
    p.add_argument("--drivers", nargs="+", default=None, help="goal teleop random direct tight (default: all)")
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
