"""Configuration objects: the cruise-control problem and the scenarios it is run on.

A :class:`CruiseParams` is everything the *controller* knows (SPEC sections 1-3):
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

NOMINAL_VARIANTS = ("open_loop", "receding")
FRONT_PROFILES = ("constant", "braking", "stop_and_go")


def require_finite(name: str, value) -> float:
    """``value`` as a finite float, else ``ValueError`` naming ``name``.

    Booleans are refused: ``True`` is a number to Python, never a gain or a
    time to a user (a ROS parameter typo such as ``dt:=true``)."""
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _require_positive(name: str, value) -> float:
    value = require_finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return value


def _require_nonnegative(name: str, value) -> float:
    value = require_finite(name, value)
    if value < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return value


@dataclass(frozen=True)
class CruiseParams:
    """What the controller knows. SI units throughout (m, s, m/s).

    ``tau`` [s], ``k`` [-]: the model ``v' = (k*u - v)/tau``.
    ``v_ref`` [m/s]; ``q, r, h``: cost weights of
    ``J = int q*(v - v_ref)^2 + r*a^2 dt + h*(v(T) - v_ref)^2``; ``T`` [s] horizon.
    ``dt`` [s]: zero-order-hold sample time.
    ``delta`` [m], ``xi`` [s or -]: constraint ``c = delta - xi*(p_f - p) <= 0``.
    ``u_min <= u_max``: the admissible command set ``U``.
    ``alpha1, alpha2 >= 0`` [1/s]: HOCBF gains, ``k1 = alpha1 + alpha2``, ``k0 = alpha1*alpha2``.
    With both 0 the row is the paper's tangency condition ``c'' <= 0``, which
    only forbids closing in faster: it does not stop an ego already closing
    in. The defaults are 0.3: small gains approach the boundary slowly, so
    the row (a continuous-time condition checked once per tick) stays valid
    under the zero-order hold (at ``alpha*dt >= 0.1`` the sampled ``c`` of
    ``robust`` was seen to overshoot by ~1e-4 m), and on the paper's
    scenario ``robust`` with 0.3 holds the gap over the whole 15 s where 0.5
    reaches the boundary and becomes infeasible (``safefilter compare``).
    ``nominal``: ``"open_loop"`` (the paper: planned once from ``v(0)``) or
    ``"receding"`` (re-planned each tick from the measured ``v`` over ``T - s``).
    ``tau_lo, tau_hi, k_lo, k_hi``: the plant box of the ``robust`` mode;
    ``None`` means "the model value" (a degenerate box, i.e. ``robust == hocbf``).
    """

    tau: float = 0.3
    k: float = 1.2
    v_ref: float = 0.6
    q: float = 1.0
    r: float = 0.5
    h: float = 1.0
    T: float = 15.0
    dt: float = 0.1
    delta: float = 1.0
    xi: float = 1.0
    u_min: float = 0.1
    u_max: float = 0.4
    alpha1: float = 0.3
    alpha2: float = 0.3
    nominal: str = "open_loop"
    tau_lo: float | None = None
    tau_hi: float | None = None
    k_lo: float | None = None
    k_hi: float | None = None

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        for name in ("tau", "k", "r", "dt", "xi"):
            set_(name, _require_positive(name, getattr(self, name)))
        for name in ("q", "h", "T", "delta", "alpha1", "alpha2"):
            set_(name, _require_nonnegative(name, getattr(self, name)))
        for name in ("v_ref", "u_min", "u_max"):
            set_(name, require_finite(name, getattr(self, name)))
        if self.u_min > self.u_max:
            raise ValueError(f"u_min must be <= u_max, got u_min={self.u_min!r} > u_max={self.u_max!r}")
        if self.nominal not in NOMINAL_VARIANTS:
            raise ValueError(f"nominal must be one of {NOMINAL_VARIANTS}, got {self.nominal!r}")
        for name, model in (("tau_lo", self.tau), ("tau_hi", self.tau), ("k_lo", self.k), ("k_hi", self.k)):
            value = getattr(self, name)
            set_(name, model if value is None else _require_positive(name, value))
        if self.tau_lo > self.tau_hi:
            raise ValueError(f"tau_lo must be <= tau_hi, got {self.tau_lo!r} > {self.tau_hi!r}")
        if self.k_lo > self.k_hi:
            raise ValueError(f"k_lo must be <= k_hi, got {self.k_lo!r} > {self.k_hi!r}")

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

    profile: str = "constant"
    p0: float = 4.0
    v0: float = 0.1
    t_brake: float = 5.0
    decel: float = 0.1
    stop_duration: float = 2.0

    def __post_init__(self):
        if self.profile not in FRONT_PROFILES:
            raise ValueError(f"profile must be one of {FRONT_PROFILES}, got {self.profile!r}")
        object.__setattr__(self, "p0", require_finite("p0", self.p0))
        object.__setattr__(self, "v0", _require_nonnegative("v0", self.v0))
        object.__setattr__(self, "t_brake", _require_nonnegative("t_brake", self.t_brake))
        object.__setattr__(self, "decel", _require_positive("decel", self.decel))
        object.__setattr__(self, "stop_duration", _require_nonnegative("stop_duration", self.stop_duration))


@dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment: controller parameters, the true plant and the front car.

    ``tau_hat, k_hat``: the plant (unknown to the controller).
    ``p0, v0``: the ego's initial position [m] and velocity [m/s].
    """

    params: CruiseParams = field(default_factory=CruiseParams)
    tau_hat: float = 0.1
    k_hat: float = 1.4
    p0: float = 0.0
    v0: float = 0.5
    front: FrontCar = field(default_factory=FrontCar)
    name: str = "custom"

    def __post_init__(self):
        if not isinstance(self.params, CruiseParams):
            raise ValueError(f"params must be a CruiseParams, got {type(self.params).__name__}")
        if not isinstance(self.front, FrontCar):
            raise ValueError(f"front must be a FrontCar, got {type(self.front).__name__}")
        object.__setattr__(self, "tau_hat", _require_positive("tau_hat", self.tau_hat))
        object.__setattr__(self, "k_hat", _require_positive("k_hat", self.k_hat))
        object.__setattr__(self, "p0", require_finite("p0", self.p0))
        object.__setattr__(self, "v0", require_finite("v0", self.v0))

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
