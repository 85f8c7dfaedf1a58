"""Configuration objects: the cruise-control problem and the scenarios it is run on.

A :class:`CruiseParams` is everything the *controller* knows:
its model ``(tau, k)``, the cost ``(q, r, h)`` and horizon ``T``, the sample
time ``dt``, the safety constraint ``c = delta - xi*(p_f - p) <= 0``, the
admissible set ``U = [u_min, u_max]``, the HOCBF gains ``alpha1, alpha2`` and
the box ``[tau_lo, tau_hi] x [k_lo, k_hi]`` used by the ``robust`` mode.

A :class:`Scenario` adds what the controller does not know: the plant
``(tau_hat, k_hat)``, the initial state and the front car. ``PAPER`` is the
experiment of the paper, Sec. V.

Both validate themselves on construction; a bad field raises ``ValueError``
naming it, so a robot never runs on a half-checked configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from safefilter.names import FALSIFY_RECOVERIES, FRONT_PROFILES, HORIZON_ROWS, INVARIANTS, NOMINAL_VARIANTS, SAMPLINGS
from safefilter.parameters import parameter, validate_fields

__all__ = ["PAPER", "CruiseParams", "FrontCar", "Scenario"]

#: Limits of the predictive nominal's horizon QP: the projection core's 16 variables; block length [ticks].
HORIZON_MAX = 16
BLOCK_MAX = 64
#: The real robot's rows (docs/design.md section 10): ticks of command history the tick keeps; the
#: delay plus the odometry's age must fit in it (``ceil((input_delay_hi + odom_latency_max)/dt) + 2``).
COMMAND_HISTORY = 64


@dataclass(frozen=True)
class CruiseParams:
    """What the controller knows. SI units throughout (m, s, m/s); each field
    is declared with its unit, check and description (:func:`parameter_specs`).

    The model is ``v' = (k*u - v)/tau``; the cost
    ``J = int q*(v - v_ref)^2 + r*a^2 dt + h*(v(T) - v_ref)^2`` over ``T``;
    the constraint ``c = delta - xi*(p_f - p) <= 0``; ``U = [u_min, u_max]``.
    The HOCBF gains give ``k1 = alpha1 + alpha2``, ``k0 = alpha1*alpha2``.
    With both 0 the row is the paper's tangency condition ``c'' <= 0``, which
    only forbids closing in faster: it does not stop an ego already closing
    in. The defaults are 0.3: small gains approach the boundary slowly, so
    the row (a continuous-time condition checked once per tick) stays valid
    under the zero-order hold (at ``alpha*dt >= 0.1`` the sampled ``c`` of
    ``robust`` was seen to overshoot by ~1e-4 m), and on the paper's
    scenario ``robust`` with 0.3 holds the gap over the whole 15 s where 0.5
    reaches the boundary and becomes infeasible (``safefilter compare``).
    ``tau_lo, tau_hi, k_lo, k_hi``: the plant box of the ``robust`` mode and
    the prior of the ``adaptive`` mode; ``None`` means "the model value" (a
    degenerate box, i.e. ``robust == hocbf``).
    ``sampling``: ``"continuous"`` (the rows above) or ``"exact"`` (rows on the
    exact zero-order-hold map, safe at and between samples for every plant of
    the box; gain ``gamma = 1 - exp(-alpha1*dt)``; ``alpha2`` is not used,
    the rows' second "gain" is ``1/tau`` of each plant; docs/design.md section 4).
    ``invariant``: with ``sampling="exact"``, ``"lag"`` keeps ``H <= 0`` (section 4),
    ``"braking"`` the larger set from which holding ``u_min`` keeps ``c <= 0`` against a
    front that keeps its speed for good (section 4.7; it falls back to the ``"lag"``
    rows for a tick where that cannot be shown, e.g. a braking front).
    ``v_noise_bound, p_noise_bound``: bounds on the ego's measurement noise; the
    rows hold for the worst measured state within them (docs/design.md section 5).
    ``falsify_after``: ``adaptive`` mode drops a sample no plant of its set
    explains (an outlier: the fallback that tick) until that many (each
    within 100 samples of the last) falsify the model (docs/design.md section 6).
    ``v_disturbance_bound`` [m/s per hold]: ``adaptive``: a process disturbance
    ``|v+ - a*v - b*u| <= v_disturbance_bound`` (a delay, a second pole) the set allows on
    top of the noise (section 6.1); ``falsify_recovery``: on falsification ``"stop"`` (the
    fallback until ``reset_model``) or ``"relearn"`` (the prior box again, the bound enlarged,
    up to ``v_disturbance_max``; section 6.4).
    ``nominal = "predictive"`` plans ``horizon`` inputs held over ``block``
    ticks each (``graded_blocks > 0``: finer blocks first), keeping
    ``c <= -horizon_margin``, under ``horizon_rows`` (:mod:`safefilter.cruise.prediction`).
    The real robot's rows (docs/design.md section 10; on when ``front_decel_max > 0``): what the
    filter is *told* about the robot, ``input_delay_lo..input_delay_hi`` (the command delay),
    ``tau2_max`` (a second pole), ``odom_latency_max`` (the oldest odometry accepted) and
    ``front_decel_max`` (how hard the front may brake, to a stop). ``Scenario.cmd_delay``,
    ``tau2`` and ``odom_*`` are the *simulated* robot's.
    """

    tau: float = parameter(0.3, unit="s", check="positive", description="model time constant of v' = (k*u - v)/tau")
    k: float = parameter(1.2, check="positive", description="model gain of v' = (k*u - v)/tau")
    v_ref: float = parameter(0.6, unit="m/s", check="finite", description="reference speed of the cost")
    q: float = parameter(1.0, check="nonnegative", description="cost weight of (v - v_ref)^2")
    r: float = parameter(0.5, check="positive", description="cost weight of the acceleration a^2")
    h: float = parameter(1.0, check="nonnegative", description="terminal cost weight of (v(T) - v_ref)^2")
    T: float = parameter(15.0, unit="s", check="nonnegative", description="horizon of the nominal law")
    dt: float = parameter(0.1, unit="s", check="positive", description="sample time (zero-order hold, control rate 1/dt)")
    delta: float = parameter(1.0, unit="m", check="nonnegative", description="safety margin of c = delta - xi*(p_f - p)")
    xi: float = parameter(1.0, check="positive", description="gap weight of c = delta - xi*(p_f - p); safe gap delta/xi")
    u_min: float = parameter(0.1, unit="m/s", check="finite", description="lower end of the admissible commands U")
    u_max: float = parameter(0.4, unit="m/s", check="finite", description="upper end of the admissible commands U")
    alpha1: float = parameter(0.3, unit="1/s", check="nonnegative", description="HOCBF gain (k1 = alpha1 + alpha2, k0 = alpha1*alpha2)")
    alpha2: float = parameter(0.3, unit="1/s", check="nonnegative", description="HOCBF gain (k1 = alpha1 + alpha2, k0 = alpha1*alpha2)")
    nominal: str = parameter("open_loop", check="choice", choices=NOMINAL_VARIANTS,
                             description="nominal law: open_loop (the paper: planned once at arming) or receding (re-planned each tick) or predictive (a horizon QP each tick)")
    tau_lo: float | None = parameter(None, unit="s", check="optional_positive", description="robust box: smallest plant tau (None / -1: the model's)")
    tau_hi: float | None = parameter(None, unit="s", check="optional_positive", description="robust box: largest plant tau (None / -1: the model's)")
    k_lo: float | None = parameter(None, check="optional_positive", description="robust box: smallest plant k (None / -1: the model's)")
    k_hi: float | None = parameter(None, check="optional_positive", description="robust box: largest plant k (None / -1: the model's)")
    sampling: str = parameter("continuous", check="choice", choices=SAMPLINGS,
                              description="rows: continuous (the HOCBF condition at the tick) or exact (safe at and between samples under the zero-order hold, docs/design.md section 4)")
    invariant: str = parameter("lag", check="choice", choices=INVARIANTS,
                               description="exact rows: the invariant kept: lag (H = c + tau*xi*(v - v_f) <= 0, docs/design.md section 4) or braking (holding u_min keeps c <= 0 against a front that keeps its speed for good, section 4.7; sampling exact only)")
    v_noise_bound: float = parameter(0.0, unit="m/s", check="nonnegative",
                                     description="bound on the ego speed measurement noise (rows hold for the worst case; adaptive: the slab width)")
    p_noise_bound: float = parameter(0.0, unit="m", check="nonnegative",
                                     description="bound on the ego position measurement noise (rows hold for the worst case)")
    falsify_after: int = parameter(1, check="count",
                                   description="adaptive: samples no plant of the set explains (each within 100 samples of the last) that falsify the model; the ones before are dropped as outliers (fallback command, INVALID_INPUT, the set kept)")
    # --- the process-disturbance bound and the falsification recovery (docs/design.md 6.1, 6.4) ---
    v_disturbance_bound: float = parameter(0.0, unit="m/s", check="nonnegative",
                                           description="adaptive: bound on the process disturbance per hold, abs(v+ - a*v - b*u) <= it for the true speeds (a delay, a second pole; safefilter identify --bounds estimates it); widens every slab on top of the noise")
    falsify_recovery: str = parameter("stop", check="choice", choices=FALSIFY_RECOVERIES,
                                      description="adaptive: when no plant of the prior explains the data: stop (the fallback until reset_model) or relearn (the prior box again with the disturbance bound enlarged to twice what would have covered the data, up to v_disturbance_max; docs/design.md 6.4)")
    v_disturbance_max: float = parameter(0.05, unit="m/s", check="positive",
                                         description="adaptive, falsify_recovery relearn: the largest disturbance bound a recovery may set; a falsification beyond it stops as with stop")
    # --- end of the disturbance block ---
    horizon: int = parameter(16, check="count", description="predictive nominal: decision variables of the horizon QP (<= 16)")
    block: int = parameter(8, check="count", description="predictive nominal: ticks each decision variable is held (<= 64); lookahead horizon*block*dt")
    horizon_margin: float = parameter(0.02, unit="m", check="nonnegative",
                                      description="predictive nominal: the plan keeps c <= -horizon_margin, so that the rows (tightened for noise) rarely bind")
    graded_blocks: int = parameter(0, check="count0",
                                   description="predictive nominal: 0, every input held block ticks; g > 0, g inputs held 1, 2, 4, .. ticks each, then blocks of block ticks (a power of two), nested in time")
    horizon_caution: float = parameter(0.0, check="nonnegative",
                                       description="predictive nominal, adaptive mode: weight of the first hold's cost averaged over the learned gain interval (0: certainty equivalence)")
    horizon_rows: str = parameter("gap", check="choice", choices=HORIZON_ROWS,
                                  description="predictive nominal: the plan's constraint at block ends: gap (c <= 0, and H = c + xi*tau*(v - v_f) <= 0 at the end), lead (H <= 0 at every block end) or rate (the exact rows' own rate H+ <= exp(-alpha1*dt)*H on the noise-tightened H, so the rows do not brake the plan; for sampling exact)")
    # -- the real robot's rows (docs/design.md section 10): what the filter is told ------------------
    front_decel_max: float = parameter(0.0, unit="m/s^2", check="nonnegative",
                                       description="real rows: the front brakes at most this hard and stops for good (v_f >= 0); > 0 turns on the rows that hold for every such front, a command delay, a second pole and stale odometry (docs/design.md section 10); 0: off (the front keeps its acceleration within a hold, section 4.2)")
    input_delay_lo: float = parameter(0.0, unit="s", check="nonnegative",
                                      description="real rows: the shortest delay from sending a command to its being in force (each command has its own delay in input_delay_lo..hi, in order)")
    input_delay_hi: float = parameter(0.0, unit="s", check="nonnegative",
                                      description="real rows: the longest delay from sending a command to its being in force (each command has its own delay in input_delay_lo..hi, in order)")
    tau2_max: float = parameter(0.0, unit="s", check="nonnegative",
                                description="real rows: the largest second pole of the plant, w' = (k*u - w)/tau, v' = (w - v)/tau2 (0: first order)")
    odom_latency_max: float = parameter(0.0, unit="s", check="nonnegative",
                                        description="real rows: the oldest odometry accepted (its age, the tick time minus its stamp); older or from the future: the fallback")
    tick_jitter_max: float = parameter(0.0, unit="s", check="nonnegative",
                                       description="real rows: each tick runs within this of its time on the dt grid (a timer's jitter), so two ticks are dt +- 2*tick_jitter_max apart; < dt/2")

    def __post_init__(self):
        validate_fields(self)
        if self.u_min > self.u_max:
            raise ValueError(f"u_min must be <= u_max, got u_min={self.u_min!r} > u_max={self.u_max!r}")
        if self.invariant == "braking" and self.sampling != "exact":
            raise ValueError(f"invariant 'braking' needs sampling='exact', got sampling={self.sampling!r}")
        if self.horizon > HORIZON_MAX:
            raise ValueError(f"horizon must be <= {HORIZON_MAX}, got {self.horizon!r}")
        if self.block > BLOCK_MAX:
            raise ValueError(f"block must be <= {BLOCK_MAX}, got {self.block!r}")
        if self.graded_blocks > 0 and self.block > 1:
            levels = self.block.bit_length() - 1
            if self.block != 1 << levels:
                raise ValueError(f"block must be a power of two when graded_blocks > 0, got {self.block!r}")
            if self.horizon < levels * self.graded_blocks + 1:
                raise ValueError(f"horizon must be >= {levels * self.graded_blocks + 1} for block={self.block} and "
                                 f"graded_blocks={self.graded_blocks}, got {self.horizon!r}")
        self._check_real_rows()
        for name, model in (("tau_lo", self.tau), ("tau_hi", self.tau), ("k_lo", self.k), ("k_hi", self.k)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, model)
        if self.tau_lo > self.tau_hi:
            raise ValueError(f"tau_lo must be <= tau_hi, got {self.tau_lo!r} > {self.tau_hi!r}")
        if self.k_lo > self.k_hi:
            raise ValueError(f"k_lo must be <= k_hi, got {self.k_lo!r} > {self.k_hi!r}")

    def _check_real_rows(self):
        """The real robot's rows' fields: consistent with each other and with ``U`` and ``dt``."""
        if self.input_delay_lo > self.input_delay_hi:
            raise ValueError(f"input_delay_lo must be <= input_delay_hi, got {self.input_delay_lo!r} > "
                             f"{self.input_delay_hi!r}")
        if self.front_decel_max == 0.0:
            for name in ("input_delay_hi", "tau2_max", "odom_latency_max", "tick_jitter_max"):
                if getattr(self, name) > 0.0:
                    raise ValueError(f"{name} needs the real rows: front_decel_max must be > 0 (how hard the front "
                                     f"may brake), got front_decel_max=0 with {name}={getattr(self, name)!r}")
            return
        if self.u_min < 0.0:
            raise ValueError(f"u_min must be >= 0 with the real rows (front_decel_max > 0: the ego's position is "
                             f"non-decreasing in every command), got {self.u_min!r}")
        if not 2.0 * self.tick_jitter_max < self.dt:
            raise ValueError(f"tick_jitter_max must be < dt/2 (ticks in order), got {self.tick_jitter_max!r} with "
                             f"dt={self.dt!r}")
        ticks = math.ceil((self.input_delay_hi + self.odom_latency_max + 4.0 * self.tick_jitter_max) / self.dt) + 2
        if ticks > COMMAND_HISTORY:
            raise ValueError(f"input_delay_hi + odom_latency_max (+ 4 tick_jitter_max) must fit in the tick's command "
                             f"history of {COMMAND_HISTORY} ticks of dt={self.dt!r} s, got input_delay_hi="
                             f"{self.input_delay_hi!r} + odom_latency_max={self.odom_latency_max!r} (tick_jitter_max="
                             f"{self.tick_jitter_max!r})")

    @property
    def real_rows(self) -> bool:
        """Whether the real robot's rows are on (``front_decel_max > 0``, docs/design.md section 10)."""
        return self.front_decel_max > 0.0

    @property
    def k1(self) -> float:
        """HOCBF gain on ``c'``: ``alpha1 + alpha2``."""
        return self.alpha1 + self.alpha2

    @property
    def k0(self) -> float:
        """HOCBF gain on ``c``: ``alpha1 * alpha2``."""
        return self.alpha1 * self.alpha2

    def replace(self, **changes) -> "CruiseParams":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class FrontCar:
    """The front car's motion, as a function of time ``t`` [s] from the start.

    ``constant``: ``v_f = v0``.
    ``braking``: ``v0`` until ``t_brake``, then decelerates at ``decel`` [m/s^2] to a stop.
    ``stop_and_go``: ``v0`` until ``t_brake``, brakes at ``decel`` to a stop,
    stands for ``stop_duration``, then accelerates at ``decel`` back to ``v0``.
    """

    profile: str = parameter("constant", check="choice", choices=FRONT_PROFILES, description="front car motion profile")
    p0: float = parameter(4.0, unit="m", check="finite", description="front car initial position")
    v0: float = parameter(0.1, unit="m/s", check="nonnegative", description="front car initial (cruise) speed")
    t_brake: float = parameter(5.0, unit="s", check="nonnegative", description="time the front car starts braking")
    decel: float = parameter(0.1, unit="m/s^2", check="positive", description="front car braking / re-acceleration")
    stop_duration: float = parameter(2.0, unit="s", check="nonnegative", description="stop_and_go: time stood still")

    def __post_init__(self):
        validate_fields(self)


@dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment: controller parameters, the true plant and the front car.

    ``tau_hat, k_hat``: the plant (unknown to the controller).
    ``p0, v0``: the ego's initial position [m] and velocity [m/s].
    ``v_noise, p_noise``: the measured ego speed and position are the true ones
    plus independent uniform noise in ``[-v_noise, v_noise]``, ``[-p_noise,
    p_noise]`` (drawn from ``numpy.random.default_rng(seed)``; the front car is
    measured exactly).
    ``cmd_delay, tau2, odom_latency, odom_rate, odom_jitter``: the real robot's
    command delay, second pole and odometry timing (docs/realism.md); all 0 is
    the paper's plant, measured at the tick.
    """

    params: CruiseParams = field(default_factory=CruiseParams)
    tau_hat: float = parameter(0.1, unit="s", check="positive", description="plant time constant (unknown to the controller)")
    k_hat: float = parameter(1.4, check="positive", description="plant gain (unknown to the controller)")
    p0: float = parameter(0.0, unit="m", check="finite", description="ego initial position")
    v0: float = parameter(0.5, unit="m/s", check="finite", description="ego initial speed")
    front: FrontCar = field(default_factory=FrontCar)
    name: str = "custom"
    v_noise: float = parameter(0.0, unit="m/s", check="nonnegative", description="ego speed measurement noise, uniform in [-v_noise, v_noise]")
    p_noise: float = parameter(0.0, unit="m", check="nonnegative", description="ego position measurement noise, uniform in [-p_noise, p_noise]")
    seed: int | None = None
    cmd_delay: float = parameter(0.0, unit="s", check="nonnegative",
                                 description="the real robot: a command sent at t is in force from t + cmd_delay (safefilter.cruise.true_plant)")
    tau2: float = parameter(0.0, unit="s", check="nonnegative",
                            description="the real robot: a second pole, w' = (k_hat*u - w)/tau_hat, v' = (w - v)/tau2 (0: first order)")
    odom_latency: float = parameter(0.0, unit="s", check="nonnegative",
                                    description="the real robot: an odometry message stamped s arrives at s + odom_latency (+ jitter)")
    odom_rate: float = parameter(0.0, unit="Hz", check="nonnegative",
                                 description="the real robot: odometry stamps every 1/odom_rate s from 0, not in step with the tick (0: one per tick, stamped odom_latency before it)")
    odom_jitter: float = parameter(0.0, unit="s", check="nonnegative",
                                   description="the real robot: each odometry message's latency is odom_latency plus uniform in [0, odom_jitter]")

    @property
    def realistic(self) -> bool:
        """Whether any condition of the real robot is on (``cmd_delay, tau2, odom_*``)."""
        return any(getattr(self, name) > 0.0 for name in ("cmd_delay", "tau2", "odom_latency", "odom_rate", "odom_jitter"))

    def __post_init__(self):
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)):
            raise ValueError(f"seed must be an int or None, got {self.seed!r}")
        if not isinstance(self.params, CruiseParams):
            raise ValueError(f"params must be a CruiseParams, got {type(self.params).__name__}")
        if not isinstance(self.front, FrontCar):
            raise ValueError(f"front must be a FrontCar, got {type(self.front).__name__}")
        validate_fields(self)
        if 0.0 < self.tau2 < 1e-4:  # safefilter.cruise.true_plant.TAU2_MIN
            raise ValueError(f"tau2 must be 0 or >= 1e-4 s (a faster pole is the first-order plant), got {self.tau2!r}")

    def replace(self, **changes) -> "Scenario":
        return replace(self, **changes)


#: The paper's experiment (Sec. V): model (0.3, 1.2), plant (0.1, 1.4), front car at 0.1 m/s from 4 m.
PAPER = Scenario(
    params=CruiseParams(),
    tau_hat=0.1,
    k_hat=1.4,
    p0=0.0,
    v0=0.5,
    front=FrontCar(profile="constant", p0=4.0, v0=0.1),
    name="paper",
)
