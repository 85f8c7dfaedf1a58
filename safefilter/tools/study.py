"""The random-plant study: every law of the filter against the true optimum ``J*`` of each plant.

A family of scenarios the controller does not know in advance: plants drawn
uniformly in ``tau in [0.05, 0.5]``, ``k in [0.8, 2.0]`` (the prior box),
``U = [0, 0.4]``, a front car at a constant speed in ``[0.05, 0.3]`` m/s
starting ``[2.5, 6]`` m ahead, ``v0 = 0.5`` m/s; the controller's model is
``(0.3, 1.2)`` and the ``robust`` box is the prior box. Each scenario is
run in closed loop (:func:`safefilter.tools.simulation.simulate`) with every law
(each mode of :data:`safefilter.names.MODES` with each nominal variant of
:data:`safefilter.names.NOMINAL_VARIANTS`) and compared with its own
constrained optimum ``J*`` (:func:`safefilter.tools.optimum.true_optimum`: the
controller that knows the plant and the front car's whole future).

Plant ``i`` of a study with seed ``s`` is drawn from
``numpy.random.default_rng([s, i])``, so a row of ``study.csv`` names its
scenario by ``(seed, plant)`` and can be re-run alone
(:func:`draw_scenario`). Measurement noise (when asked for) uses the same
seed sequence, one stream per run.

::

    from safefilter.tools.study import StudyConfig, run_study, summarise
    rows = run_study(StudyConfig(plants=60))
    for law, s in summarise(rows).items():
        print(law, s["median"], s["p90"], s["max_c"])
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import asdict, dataclass, fields

import numpy as np

from safefilter.names import NOMINAL_VARIANTS
from safefilter.cruise.params import CruiseParams, FrontCar, Scenario
from safefilter.cruise.presets import mode_defaults
from safefilter.parameters import require_finite

__all__ = ["CONDITIONS", "StudyConfig", "draw_scenario", "study_laws", "run_plant", "run_study", "summarise", "write_csv",
           "study_figure", "CSV_COLUMNS"]

#: One row per (run, law) of ``study.csv``.
CSV_COLUMNS = ("seed", "plant", "tau_hat", "k_hat", "front_v", "front_p0", "v_noise", "p_noise", "noise_seed", "law",
               "mode", "nominal", "max_c", "n_c_pos", "n_relaxed", "horizon_fallbacks", "braking_fallbacks", "J_act", "J_star", "J_ratio", "optimum_feasible",
               "condition", "cmd_delay", "tau2", "odom_latency", "front_decel", "max_c_between", "falsified",
               "fallback_ticks", "ticks", "stuck", "recoveries", "J_floor", "J_floor_ratio")

#: The real robot's conditions (docs/realism.md): each run of a plant under each asked for.
#: ``ideal``: the paper's plant measured at the tick; ``command_delay``, ``second_pole``,
#: ``odometry_latency``: one condition of the true robot each, against a constant front;
#: ``front_braking``: the front brakes to a stop, the filter's own law drives;
#: ``front_braking_pushy``: the same, an external controller commanding ``u_max`` (``filter_command``).
CONDITIONS = ("ideal", "command_delay", "second_pole", "odometry_latency", "front_braking", "front_braking_pushy")
#: A run is stuck when it ends below this speed [m/s] with free road ahead (the front moving,
#: or the gap beyond the safe gap by more than ``STUCK_GAP`` m).
STUCK_SPEED = 0.01
STUCK_GAP = 0.5


def _modes() -> tuple[str, ...]:
    # the shared list, so a new mode (adaptive) joins the study without an edit here
    from safefilter.names import MODES

    return tuple(MODES)


def _range(name, value, positive=False) -> tuple[float, float]:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {value!r}") from None
    lo, hi = require_finite(name, lo), require_finite(name, hi)
    if lo > hi:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    if positive and lo <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class StudyConfig:
    """The family of scenarios and the laws run on it (defaults: issue 11's family).

    ``plants``: number of scenarios; ``seed``: the study's seed (plant ``i``
    uses ``default_rng([seed, i])``). ``tau_range, k_range``: the plants, and
    the ``robust``/``adaptive`` box. ``front_speed`` [m/s], ``front_gap`` [m]:
    the constant front car's speed and start ahead of the ego. ``u_min, u_max``:
    ``U``. ``v0`` [m/s]: the ego's initial speed. ``model``: the controller's
    ``(tau, k)``, or ``None``: each plant's own (the oracle, to see
    what the nominal law gives when the model is right). ``box_is_plant``: the ``robust``/``adaptive``
    box is each run's own plant, a point (with ``model=None``: the filter told the true plant, so what
    is left of the cost is the told bounds' and the plan's, not learning's). ``v_noise, p_noise``: uniform measurement noise bounds
    [m/s, m] (needs the noisy simulation of issue 10). ``modes``, ``nominals``:
    the laws (default: every mode of the filter, every nominal variant).
    ``params``: the rest of the controller's parameters (cost, ``T``, ``dt``,
    gains); its ``tau, k, u_min, u_max``, box and nominal are set by the study, and
    ``adaptive`` always runs with exact rows (:meth:`controller_params`).
    """

    plants: int = 60
    seed: int = 0
    tau_range: tuple[float, float] = (0.05, 0.5)
    k_range: tuple[float, float] = (0.8, 2.0)
    front_speed: tuple[float, float] = (0.05, 0.3)
    front_gap: tuple[float, float] = (2.5, 6.0)
    u_min: float = 0.0
    u_max: float = 0.4
    v0: float = 0.5
    model: tuple[float, float] | None = (0.3, 1.2)
    box_is_plant: bool = False
    v_noise: float = 0.0
    p_noise: float = 0.0
    modes: tuple[str, ...] | None = None
    nominals: tuple[str, ...] | None = None
    params: CruiseParams = CruiseParams()
    conditions: tuple[str, ...] = ("ideal",)
    cmd_delay: tuple[float, float] = (0.02, 0.1)
    tau2: tuple[float, float] = (0.01, 0.05)
    odom_latency: tuple[float, float] = (0.02, 0.06)
    front_decel: tuple[float, float] = (0.3, 1.5)
    front_brake_time: tuple[float, float] = (2.0, 8.0)
    odom_jitter: float = 0.0

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        if isinstance(self.plants, bool) or not isinstance(self.plants, (int, np.integer)) or self.plants < 1:
            raise ValueError(f"plants must be a positive integer, got {self.plants!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        set_("tau_range", _range("tau_range", self.tau_range, positive=True))
        set_("k_range", _range("k_range", self.k_range, positive=True))
        set_("front_speed", _range("front_speed", self.front_speed))
        set_("front_gap", _range("front_gap", self.front_gap))
        try:
            tau, k = (0.0, 0.0) if self.model is None else (require_finite("model", x) for x in self.model)
        except (TypeError, ValueError):
            raise ValueError(f"model must be a pair (tau, k) of positive numbers, got {self.model!r}") from None
        if self.model is not None and (tau <= 0.0 or k <= 0.0):
            raise ValueError(f"model must be a pair (tau, k) of positive numbers, got {self.model!r}")
        set_("model", None if self.model is None else (tau, k))
        if not isinstance(self.box_is_plant, (bool, np.bool_)):
            raise ValueError(f"box_is_plant must be True or False, got {self.box_is_plant!r}")
        for name in ("u_min", "u_max", "v0", "v_noise", "p_noise"):
            set_(name, require_finite(name, getattr(self, name)))
        if self.v_noise < 0.0 or self.p_noise < 0.0:
            raise ValueError(f"v_noise and p_noise must be >= 0, got {self.v_noise!r}, {self.p_noise!r}")
        if self.front_speed[0] < 0.0:
            raise ValueError(f"front_speed must be >= 0, got {self.front_speed!r}")
        modes = _modes() if self.modes is None else tuple(self.modes)
        nominals = NOMINAL_VARIANTS if self.nominals is None else tuple(self.nominals)
        for mode in modes:
            if mode not in _modes():
                raise ValueError(f"modes must be among {_modes()}, got {mode!r}")
        for nominal in nominals:
            if nominal not in NOMINAL_VARIANTS:
                raise ValueError(f"nominals must be among {NOMINAL_VARIANTS}, got {nominal!r}")
        if not modes or not nominals:
            raise ValueError("modes and nominals must not be empty")
        set_("modes", modes)
        set_("nominals", nominals)
        conditions = tuple(self.conditions)
        if not conditions or any(c not in CONDITIONS for c in conditions):
            raise ValueError(f"conditions must be among {CONDITIONS}, got {self.conditions!r}")
        set_("conditions", conditions)
        set_("cmd_delay", _range("cmd_delay", self.cmd_delay))
        set_("tau2", _range("tau2", self.tau2, positive=True))
        set_("odom_latency", _range("odom_latency", self.odom_latency))
        set_("front_decel", _range("front_decel", self.front_decel, positive=True))
        set_("front_brake_time", _range("front_brake_time", self.front_brake_time))
        set_("odom_jitter", require_finite("odom_jitter", self.odom_jitter))
        if self.odom_jitter < 0.0:
            raise ValueError(f"odom_jitter must be >= 0, got {self.odom_jitter!r}")
        for name in ("cmd_delay", "odom_latency", "front_brake_time"):
            if getattr(self, name)[0] < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not isinstance(self.params, CruiseParams):
            raise ValueError(f"params must be a CruiseParams, got {type(self.params).__name__}")
        # the controller's parameters: validated here, once, rather than in a worker
        self.controller_params()

    def controller_params(self, nominal: str | None = None, plant=None, mode: str | None = None) -> CruiseParams:
        """The controller's :class:`CruiseParams` of the study (``nominal`` default: ``params.nominal``;
        ``plant = (tau_hat, k_hat)`` is the model when ``model`` is ``None``, and the box when
        ``box_is_plant``). For
        ``mode="adaptive"`` the rows are exact whatever ``params.sampling`` says: that is the law
        with a guarantee (:func:`~safefilter.cruise.presets.mode_defaults`, docs/presets.md)."""
        tau, k = self.model or plant or (self.params.tau, self.params.k)
        changes = dict(tau=tau, k=k, u_min=self.u_min, u_max=self.u_max, tau_lo=self.tau_range[0],
                       tau_hi=self.tau_range[1], k_lo=self.k_range[0], k_hi=self.k_range[1])
        if self.box_is_plant and plant is not None:
            changes.update(tau_lo=plant[0], tau_hi=plant[0], k_lo=plant[1], k_hi=plant[1])
        names = CruiseParams.field_names()
        # the filter is told the noise bounds when it can use them (issue 10's fields)
        if "v_noise_bound" in names:
            changes.update(v_noise_bound=self.v_noise, p_noise_bound=self.p_noise)
        if nominal is not None:
            changes["nominal"] = nominal
        if mode is not None:
            changes.update(mode_defaults(mode))
        return self.params.replace(**changes)


def study_laws(config: StudyConfig) -> list[tuple[str, str, str]]:
    """``(law, mode, nominal)`` of every law of the study, ``law = "mode/nominal"``."""
    return [(f"{mode}/{nominal}", mode, nominal) for mode in config.modes for nominal in config.nominals]


def draw_scenario(config: StudyConfig, i: int, condition: str = "ideal") -> Scenario:
    """Scenario ``i`` of the study: plant, front car (and noise seed) from ``default_rng([seed, i])``;
    under a real-robot ``condition`` (:data:`CONDITIONS`) the same plant and front, with the
    condition's delay, pole, latency or braking from ``default_rng([seed, i, 1])``. ``odom_jitter > 0``:
    under every condition, each odometry message's latency has up to that much more (its stamp is
    as much earlier, so two ticks' ages differ by up to it: a timer's jitter)."""
    sc = _draw_ideal(config, i)
    if config.odom_jitter > 0.0:
        sc = sc.replace(odom_jitter=config.odom_jitter)
    if condition == "ideal":
        return sc
    if condition not in CONDITIONS:
        raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")
    rng = np.random.default_rng([config.seed, i, 1])
    delay, tau2, latency = rng.uniform(*config.cmd_delay), rng.uniform(*config.tau2), rng.uniform(*config.odom_latency)
    decel, t_brake = rng.uniform(*config.front_decel), rng.uniform(*config.front_brake_time)
    name = f"{sc.name}-{condition}"
    if condition == "command_delay":
        return sc.replace(cmd_delay=delay, name=name)
    if condition == "second_pole":
        return sc.replace(tau2=tau2, name=name)
    if condition == "odometry_latency":
        return sc.replace(odom_latency=latency, name=name)
    front = FrontCar(profile="braking", p0=sc.front.p0, v0=sc.front.v0, t_brake=t_brake, decel=decel)
    return sc.replace(front=front, name=name)


def _draw_ideal(config: StudyConfig, i: int) -> Scenario:
    rng = np.random.default_rng([config.seed, i])
    tau_hat = rng.uniform(*config.tau_range)
    k_hat = rng.uniform(*config.k_range)
    front_v = rng.uniform(*config.front_speed)
    front_p0 = rng.uniform(*config.front_gap)
    noise = {}
    if config.v_noise > 0.0 or config.p_noise > 0.0:
        if "v_noise" not in {f.name for f in fields(Scenario)}:
            raise ValueError("v_noise/p_noise need the noisy simulation (Scenario.v_noise, issue 10)")
        noise = dict(v_noise=config.v_noise, p_noise=config.p_noise, seed=int(rng.integers(2**63 - 1)))
    return Scenario(params=config.controller_params(), tau_hat=tau_hat, k_hat=k_hat, p0=0.0, v0=config.v0,
                    front=FrontCar(profile="constant", p0=front_p0, v0=front_v), name=f"study-{config.seed}-{i}",
                    **noise)


def run_plant(config: StudyConfig, i: int) -> list[dict]:
    """Scenario ``i`` under each condition with every law: one row (``CSV_COLUMNS``) per (condition, law)."""
    from safefilter.core import INVALID_INPUT, RELAXED
    from safefilter.tools.optimum import true_optimum
    from safefilter.tools.simulation import simulate

    rows = []
    for condition in config.conditions:
        sc = draw_scenario(config, i, condition)
        star = true_optimum(sc)  # of the true plant: the delay and the second pole included
        floor = _braking_floor(sc, config.params.front_decel_max)
        for law, mode, nominal in study_laws(config):
            params = config.controller_params(nominal, (sc.tau_hat, sc.k_hat), mode)
            command = params.u_max if condition == "front_braking_pushy" else None
            tr = simulate(sc, mode=mode, params=params, command=command)
            stuck = tr.v[-1] < STUCK_SPEED and (tr.v_f[-1] > STUCK_SPEED or tr.c[-1] < -STUCK_GAP)
            rows.append(dict(
                seed=config.seed, plant=i, tau_hat=sc.tau_hat, k_hat=sc.k_hat, front_v=sc.front.v0,
                front_p0=sc.front.p0, v_noise=config.v_noise, p_noise=config.p_noise,
                noise_seed=-1 if getattr(sc, "seed", None) is None else int(sc.seed), law=law, mode=mode,
                nominal=nominal, max_c=tr.max_c, n_c_pos=tr.n_violations,
                n_relaxed=int(np.count_nonzero(tr.status == RELAXED)), horizon_fallbacks=tr.horizon_fallbacks,
                braking_fallbacks=tr.braking_fallbacks, J_act=tr.J_act, J_star=star.J,
                J_ratio=tr.J_act / star.J if star.J > 0.0 else math.nan, optimum_feasible=bool(star.feasible),
                condition=condition, cmd_delay=sc.cmd_delay, tau2=sc.tau2, odom_latency=sc.odom_latency,
                front_decel=sc.front.decel if sc.front.profile == "braking" else 0.0,
                max_c_between=tr.max_c_between, falsified=bool(tr.falsified),
                fallback_ticks=int(np.count_nonzero(tr.status == INVALID_INPUT)), ticks=int(tr.u.size),
                stuck=bool(stuck), recoveries=int(tr.recoveries), J_floor=floor,
                J_floor_ratio=tr.J_act / floor if floor > 0.0 else math.nan,
            ))
    return rows


def _braking_floor(scenario: Scenario, front_decel_max: float) -> float:
    """The cost floor of a filter told ``front_decel_max > 0`` (``true_optimum(..., front_decel_max)``:
    no causal controller that could stop behind such a front costs less); NaN without the bound or
    where the floor is infeasible."""
    from safefilter.tools.optimum import true_optimum

    if not front_decel_max > 0.0:
        return math.nan
    try:
        return true_optimum(scenario, front_decel_max=front_decel_max).J
    except ValueError:
        return math.nan


def _run_plant_args(args):
    return run_plant(*args)


def run_study(config: StudyConfig, jobs: int = 1) -> list[dict]:
    """Every plant of ``config`` with every law; ``jobs > 1`` runs plants in that many processes.

    Rows are in plant order whatever ``jobs`` is (the runs are deterministic)."""
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    work = [(config, i) for i in range(config.plants)]
    if jobs == 1:
        per_plant = [run_plant(config, i) for i in range(config.plants)]
    else:
        import multiprocessing

        # spawn, not fork: numba and OSQP hold threads and locks that a fork would copy mid-use
        with multiprocessing.get_context("spawn").Pool(jobs) as pool:
            per_plant = pool.map(_run_plant_args, work, chunksize=1)
    return [row for rows in per_plant for row in rows]


def _median_p90(values) -> tuple[float, float]:
    """The median and 90th percentile of the finite ``values`` (NaN, NaN when there are none)."""
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    if not finite.size:
        return math.nan, math.nan
    return float(np.median(finite)), float(np.percentile(finite, 90))


def summarise(rows: list[dict]) -> dict[str, dict]:
    """Per law (in first-seen order; ``"condition law"`` under a real-robot condition): ``median``,
    ``p90`` of ``J_act/J*``, the largest ``max_c`` (and between samples, ``max_c_between``), the
    number of runs with ``c > 0`` at a sample (``runs_violating``) and at a sample or between
    (``runs_violating_between``), the RELAXED ticks, horizon and braking fallbacks in all, the runs
    falsified (at the end) and recovered from a falsification (``recovered``) and stuck, the share of ticks sending the fallback, and the number of runs;
    ``floor_median``, ``floor_p90`` of ``J_act/J_floor`` where the filter is told ``front_decel_max``
    (the braking floor, :func:`_braking_floor`), else NaN."""
    out = {}

    def key(r):
        condition = r.get("condition", "ideal")
        return r["law"] if condition == "ideal" else f"{condition} {r['law']}"

    for name in dict.fromkeys(key(r) for r in rows):
        mine = [r for r in rows if key(r) == name]
        median, p90 = _median_p90([r["J_ratio"] for r in mine])
        floor_median, floor_p90 = _median_p90([r.get("J_floor_ratio", math.nan) for r in mine])
        between = [r.get("max_c_between", r["max_c"]) for r in mine]
        ticks = sum(r.get("ticks", 0) for r in mine)
        out[name] = dict(
            runs=len(mine),
            median=median,
            p90=p90,
            floor_median=floor_median,
            floor_p90=floor_p90,
            max_c=max(r["max_c"] for r in mine),
            max_c_between=max(between),
            runs_violating=sum(r["max_c"] > 0.0 for r in mine),
            runs_violating_between=sum(c > 0.0 for c in between),
            relaxed_ticks=sum(r["n_relaxed"] for r in mine),
            horizon_fallbacks=sum(r["horizon_fallbacks"] for r in mine),
            braking_fallbacks=sum(r["braking_fallbacks"] for r in mine),
            falsified=sum(bool(r.get("falsified", False)) for r in mine),
            recovered=sum(int(r.get("recoveries", 0)) > 0 for r in mine),
            stuck=sum(bool(r.get("stuck", False)) for r in mine),
            fallback_share=sum(r.get("fallback_ticks", 0) for r in mine) / ticks if ticks else 0.0,
        )
    return out


def write_csv(rows: list[dict], path) -> None:
    """``study.csv``: one row per (run, law), columns :data:`CSV_COLUMNS`, floats at full precision."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            w.writerow([repr(float(r[c])) if isinstance(r[c], float) else r[c] for c in CSV_COLUMNS])


def study_figure(rows: list[dict], path) -> None:
    """``study.png``: per law, the distribution of ``J_act/J*`` (log scale) and of the largest ``c``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    laws = list(dict.fromkeys(r["law"] for r in rows))
    ratio = [[r["J_ratio"] for r in rows if r["law"] == law and np.isfinite(r["J_ratio"])] for law in laws]
    max_c = [[r["max_c"] for r in rows if r["law"] == law] for law in laws]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(max(6.0, 0.9 * len(laws) + 2.0), 7.0), sharex=True)
    positions = np.arange(1, len(laws) + 1)
    ax1.boxplot(ratio, positions=positions, whis=(10, 90), showfliers=True)
    ax1.set_yscale("log")
    ax1.axhline(1.0, color="0.5", lw=0.8)
    ax1.set_ylabel("J_act / J*  (whiskers 10-90 %)")
    ax1.set_title(f"{len(ratio[0]) if ratio else 0} plants per law")
    ax2.boxplot(max_c, positions=positions, whis=(0, 100))
    ax2.axhline(0.0, color="r", lw=0.8)
    ax2.set_ylabel("largest sampled c [m]")
    ax2.set_xticks(positions, laws, rotation=30, ha="right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def config_text(config: StudyConfig) -> str:
    """One line naming the study's family and seed (printed by ``safefilter study``)."""
    d = asdict(config)
    params = d.pop("params")
    text = ", ".join(f"{k} = {v}" for k, v in d.items())
    predictive = ", ".join(f"{name} = {params[name]}" for name in ("horizon", "block", "graded_blocks", "horizon_rows",
                                                                   "horizon_margin", "horizon_caution"))
    return (text + f", sampling = {params['sampling']}, invariant = {params['invariant']}, alpha1 = {params['alpha1']}, alpha2 = {params['alpha2']}, "
            + predictive)


def write_outputs(rows: list[dict], out_dir) -> tuple[str, str]:
    """``study.csv`` and ``study.png`` in ``out_dir`` (created); returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    csv_path = os.path.join(out_dir, "study.csv")
    png_path = os.path.join(out_dir, "study.png")
    write_csv(rows, csv_path)
    study_figure(rows, png_path)
    return csv_path, png_path
