"""The ``safety_filter`` node's logic, free of ROS (tested without rclpy).

The node hands every received message to :class:`SafetyLogic` and publishes what
:meth:`SafetyLogic.tick` returns. Per tick: the inputs (missing, stale by receipt time on the node
clock, or invalid), arming (``s = 0`` at the first tick after an arm request or, with ``arm_gap``, a
close enough gap), the command (the fallback when not armed or on bad input; else the filter's
command from the built-in law or an external nominal) and its diagnostic level; a backward clock
jump drops the inputs and disarms. All times are integer nanoseconds of the node clock.

Why receipt time, the steps in full and the front acceleration estimate: docs/ros.md
("Implementation notes").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from safefilter.names import ERROR, INVALID_INPUT, OK, RELAXED, WARN
from safefilter.ros.config import NodeConfig, node_parameter_specs
from safefilter.ros.inputs import AccelEstimator, InputSlot, NominalSlot, ScanFront

__all__ = [
    "OK",
    "WARN",
    "ERROR",
    "NodeConfig",
    "InputSlot",
    "AccelEstimator",
    "TickOutput",
    "SafetyLogic",
    "DiagnosticsThrottle",
    "node_parameter_specs",
]

class DiagnosticsThrottle:
    """When to publish ``/diagnostics``: at once on a change of level or message, else every ``period`` [s].

    ``period = 0``: every tick. Times are node-clock ns; a clock that goes backwards
    (a sim restart) publishes and restarts the period.
    """

    def __init__(self, period: float):
        self.period_ns = int(round(float(period) * 1e9))
        self._last_ns: int | None = None
        self._key = None

    def due(self, now_ns: int, level: int, message: str) -> bool:
        key = (level, message)
        last = self._last_ns
        if (
            self.period_ns <= 0
            or last is None
            or key != self._key
            or now_ns - last >= self.period_ns
            or now_ns < last
        ):
            self._last_ns, self._key = now_ns, key
            return True
        return False


@dataclass
class TickOutput:
    """What one tick publishes: the command ``u`` and the diagnostics (``level``, ``message``, ``values``).

    ``publish``: whether the command goes out (false only before arming with
    ``publish_before_arm = False``; the diagnostics go out regardless).
    ``nominal``: the external nominal message the command was made from (its other fields are
    passed through: OK, constraint active, RELAXED, inactive), ``None`` for the built-in law and for
    every fallback, whatever its reason (all other fields zero: the node's own stop, never a steering
    command the filter did not accept with its speed).
    """

    u: float
    level: int
    message: str
    armed: bool
    s: float
    status: int | None = None
    values: dict = field(default_factory=dict)
    publish: bool = True
    nominal: object = None


def _default_filter_factory(config: NodeConfig):
    from safefilter.cruise.filter import CruiseFilter

    return CruiseFilter(config.params, mode=config.mode, backend=config.backend)


class SafetyLogic:
    """The node's state machine (module docstring). ``filter_factory(config)`` builds the filter."""

    def __init__(self, config: NodeConfig, filter_factory=_default_filter_factory):
        self._factory = filter_factory
        self.ego = InputSlot()
        self.front = InputSlot()
        self.nominal = NominalSlot()
        self.armed = False
        self.arm_ns: int | None = None
        self.arm_v0: float | None = None
        self._arm_request = False
        self.ticks = 0
        self.clock_jumps = 0
        self._last_now: int | None = None
        self.configure(config)

    # ------------------------------------------------------------------ config
    def configure(self, config: NodeConfig):
        """(Re)build the filter for a new configuration. An armed run keeps ``s`` and its ``v0``;
        in ``adaptive`` mode the new filter learns again from its prior box (the conservative
        choice: a changed box, ``dt`` or noise bound would invalidate the old set)."""
        filt = self._factory(config)
        self.config = config
        self.filter = filt
        self._recoveries_seen = 0  # adaptive, relearn: the filter's model_recoveries at the last tick
        self.accel = AccelEstimator(config.front_accel_tau, max_gap=config.input_timeout)
        scan_key = (config.scan_half_angle, config.scan_offset, config.front_speed_tau, config.input_timeout)
        if getattr(self, "_scan_key", None) != scan_key:  # kept otherwise: a rebuilt one re-estimates v_f
            self.scan = ScanFront(*scan_key)
            self._scan_key = scan_key
        if self.armed and self.arm_v0 is not None:
            self.filter.reset(v0=self.arm_v0)

    def warm_up(self):
        """Run the filter once (compiles the numba kernels) and leave it unarmed."""
        f = self._factory(self.config)
        f.reset(v0=0.5)
        f.step(0.0, 0.0, 0.5, 4.0, 0.1, 0.0)
        f.filter_command(0.3, 0.0, 0.5, 4.0, 0.1, 0.0)

    # ------------------------------------------------------------------ inputs
    def on_ego(self, p, v, stamp_ns: int, now_ns: int):
        self.ego.update(p, v, stamp_ns, now_ns)

    def on_front(self, p, v, stamp_ns: int, now_ns: int):
        self.front.update(p, v, stamp_ns, now_ns)
        if self.config.front_accel == "estimate":
            self.accel.update(v, stamp_ns)

    def on_scan(self, scan, stamp_ns: int, now_ns: int):
        """A ``LaserScan`` as ``(angle_min, angle_increment, range_min, range_max, ranges)``
        (``front_source = "scan"``; ignored otherwise). The ego odometry at hand places it in the world."""
        if self.config.front_source != "scan":
            return
        ego = self.ego
        self.scan.update(scan, stamp_ns, now_ns, ego.p, ego.v, ego.stamp_ns)
        if self.config.front_accel == "estimate":
            self.accel.update(self.scan.v_f, stamp_ns)  # NaN until estimated: restarts the estimate

    def on_nominal(self, u, msg, stamp_ns: int, now_ns: int, finite: bool = True):
        """An external nominal command (``nominal_cmd_topic``): ``u`` its ``linear.x``, ``msg`` the message,
        ``finite`` whether all its fields are finite."""
        self.nominal.update(u, msg, stamp_ns, now_ns, finite)

    def request_arm(self, arm: bool):
        """``True``: arm at the next tick (``s = 0`` there); ``False``: disarm now."""
        if arm:
            if not self.armed:
                self._arm_request = True
        else:
            self._arm_request = False
            self.armed = False
            self.arm_ns = None
            self.arm_v0 = None

    def on_clock_jump(self):
        """The node clock went backwards (a simulator restarted, a bag looped under ``use_sim_time``):
        every input and estimate is from another time line, so drop them and disarm. The node
        recovers when fresh inputs arrive and it is armed again."""
        self.clock_jumps += 1
        for slot in (self.ego, self.front, self.nominal, self.scan):
            slot.clear()
        self.accel.reset()
        self.request_arm(False)
        self._last_now = None

    def ego_timed_out(self, now_ns: int) -> bool:
        """Ego odometry missing or older than ``input_timeout`` (the ``publish_on = "ego"`` watchdog)."""
        return self.ego.problem(now_ns, self.config.input_timeout) in ("missing", "stale")

    def nominal_timed_out(self, now_ns: int) -> bool:
        """Nominal command missing or older than ``input_timeout`` (the ``publish_on = "nominal"`` watchdog)."""
        return self.nominal.problem(now_ns, self.config.input_timeout) in ("missing", "stale")

    # ------------------------------------------------------------------ tick
    def tick(self, now_ns: int) -> TickOutput:
        """One control tick at node time ``now_ns``; never raises, never returns a non-finite ``u``."""
        try:
            return self._tick(int(now_ns))
        except Exception as exc:  # noqa: BLE001 - the control loop must not die
            return TickOutput(
                u=self.config.fallback_command,
                level=ERROR,
                message=f"internal error: {type(exc).__name__}: {exc}",
                armed=self.armed,
                s=math.nan,
                publish=self.armed or self.config.publish_before_arm,
            )

    def _front(self):
        """``(p_f, v_f, slot, name)`` of the configured front source."""
        if self.config.front_source == "scan":
            scan = self.scan
            return self.ego.p + scan.gap, scan.v_f, scan, "front scan"
        return self.front.p, self.front.v, self.front, "front odometry"

    def _tick(self, now_ns: int) -> TickOutput:
        cfg = self.config
        if self._last_now is not None and now_ns < self._last_now:
            self.on_clock_jump()  # (the node's jump callback normally got there first)
        self._last_now = now_ns
        self.ticks += 1
        a_f = self.accel.value if cfg.front_accel == "estimate" else 0.0
        p_f, v_f, front_slot, front_name = self._front()
        external = bool(cfg.nominal_cmd_topic)
        values = {
            "p": self.ego.p,
            "v": self.ego.v,
            "p_f": p_f,
            "v_f": v_f,
            "a_f": a_f,
            "gap": p_f - self.ego.p,
            "ego_stamp": self.ego.stamp_ns * 1e-9,
            "front_stamp": front_slot.stamp_ns * 1e-9,
            "ego_age": self.ego.age(now_ns),
            "front_age": front_slot.age(now_ns),
            "mode": cfg.mode,
            "active": cfg.active,
            "tick": self.ticks,
        }
        if cfg.front_source == "scan":
            values["scan_range"] = self.scan.range
        if external:
            values["nominal_age"] = self.nominal.age(now_ns)
        if self.clock_jumps:
            values["clock_jumps"] = self.clock_jumps
        problems = []
        inputs = [("ego odometry", self.ego), (front_name, front_slot)]
        if external:
            inputs.append(("nominal command", self.nominal))
        for name, slot in inputs:
            why = slot.problem(now_ns, cfg.input_timeout)
            if why:
                problems.append(f"{name} {why}")
        if not math.isfinite(a_f):
            problems.append("front acceleration estimate non-finite")

        def out(u, level, message, status=None, s=math.nan, nominal=None):
            values.update(u=u, armed=self.armed, s=s)
            return TickOutput(
                u=u,
                level=level,
                message=message,
                armed=self.armed,
                s=s,
                status=status,
                values=values,
                publish=self.armed or cfg.publish_before_arm,
                nominal=nominal,
            )

        fallback = cfg.fallback_command
        if problems:
            self._no_sample()
            return out(fallback, ERROR, "; ".join(problems) + ": fallback command")

        if not self.armed:
            gap_arm = cfg.arm_gap > 0.0 and (p_f - self.ego.p) <= cfg.arm_gap
            if self._arm_request or gap_arm:
                self.armed, self._arm_request = True, False
                self.arm_ns, self.arm_v0 = now_ns, self.ego.v
                self.filter.reset(v0=self.ego.v)
            else:
                self._no_sample()
                return out(fallback, OK, "waiting for arm")

        s = (now_ns - self.arm_ns) * 1e-9
        # The real robot's row predicts the ego from its odometry's stamp (the same robot's clock)
        # to now; the front's stamp is another robot's and is not used: a front measurement taken
        # earlier only lowers the worst front under front_decel_max (docs/ros.md).
        age = 0.0
        if cfg.params.real_rows:
            age = values["odom_age"] = (now_ns - self.ego.stamp_ns) * 1e-9
        if external:
            res = self.filter.filter_command(self.nominal.u, self.ego.p, self.ego.v, p_f, v_f, a_f, age)
            msg = self.nominal.msg
        else:
            res = self.filter.step(s, self.ego.p, self.ego.v, p_f, v_f, a_f, age)
            msg = None
        u, status = float(res.u), int(res.status)
        slack = _max_slack(res.slack)
        values.update(u_nom=float(res.u_nom), c=float(res.c), c_dot=float(res.c_dot), slack=slack, status=status)
        # nominal "predictive": horizon problems that fell back to the PMP law so far
        values["horizon_fallbacks"] = int(getattr(self.filter, "horizon_fallbacks", 0))
        # invariant "braking": ticks whose rows fell back to the lag rows (a braking front, ...)
        values["braking_fallbacks"] = int(getattr(self.filter, "braking_fallbacks", 0))
        adaptive = cfg.mode == "adaptive"
        if adaptive:
            self._learning_values(values)
            if self.filter.model_falsified:
                return out(fallback, ERROR, "plant model falsified: no plant of the prior box tau_lo..k_hi explains "
                           "the measurements: fallback command (reset_model to learn again; a disturbance bound of "
                           f"{self.filter.v_disturbance_needed:.3g} m/s would have covered them)", status, s)
            if self.filter.sample_rejected:
                return out(fallback, ERROR, "ego speed inconsistent with every plant of the learned set (an outlier?): "
                           f"sample dropped, fallback command; {cfg.params.falsify_after} falsify the model",
                           status, s)
        if cfg.params.real_rows:
            values["real_row"] = self.filter.real_row
            if self.filter.real_row == "stale":
                return out(fallback, ERROR, f"ego odometry stamped {age:.3g} s before now (outside 0..odom_latency_max "
                           f"{cfg.params.odom_latency_max:.3g} s: a clock not in step?): fallback command", status, s)
        if status == INVALID_INPUT or not math.isfinite(u):
            return out(fallback, ERROR, "filter rejected the input: fallback command", status, s)
        recovered = adaptive and values["model_recoveries"] > self._recoveries_seen
        if recovered:
            # a valid tick on the prior box's rows: the command goes out, the WARN says what happened
            self._recoveries_seen = values["model_recoveries"]
        if not cfg.active:
            # the nominal as it came (external) or as the law made it; finite (checked above / by the law)
            u_pass = self.nominal.u if external else float(res.u_nom)
            if adaptive:
                self.filter.record_applied(u_pass)  # the filter learns from what the robot is sent
            return out(u_pass, WARN, "filter inactive", status, s, msg)
        if recovered:
            return out(u, WARN, "plant model falsified: learning again from the prior box with "
                       f"v_disturbance_bound {values['v_disturbance_bound']:.3g} m/s (the data needed "
                       f"{values['v_disturbance_needed']:.3g}; recovery {values['model_recoveries']})", status, s, msg)
        if status == RELAXED:
            return out(u, WARN, f"RELAXED: infeasible, least violation {slack:.3g}", status, s, msg)
        active = abs(u - float(res.u_nom)) > 1e-12
        return out(u, OK, "constraint active" if active else "ok", status, s, msg)


    def _no_sample(self):
        """A tick that does not go through the filter: ``adaptive`` mode must not take the next
        tick's speed as the end of a hold that began at its last tick (the holds in between had
        other commands, the fallback, and the sample would span more than one ``dt``)."""
        if self.config.mode == "adaptive":
            self.filter.record_applied(math.nan)

    def _learning_values(self, values: dict):
        """``adaptive`` mode: the box of the plants still consistent with the measurements and the
        point estimate the nominal law uses, for the diagnostics."""
        tau_lo, tau_hi, k_lo, k_hi = self.filter.parameter_box()
        tau_est, k_est = self.filter.model_estimate()
        values.update(tau_lo=tau_lo, tau_hi=tau_hi, k_lo=k_lo, k_hi=k_hi, tau_est=tau_est, k_est=k_est,
                      model_falsified=self.filter.model_falsified, rejected_samples=self.filter.rejected_samples,
                      # samples taken, and (real rows) not taken: the odometry's stamps not dt apart
                      learned_samples=self.filter.learned_samples, skipped_samples=self.filter.skipped_samples,
                      # the disturbance bound in use, what would have covered the data at the last
                      # falsification, and the recoveries so far (docs/design.md 6.4)
                      v_disturbance_bound=self.filter.v_disturbance_bound,
                      v_disturbance_needed=self.filter.v_disturbance_needed,
                      model_recoveries=self.filter.model_recoveries)

    def reset_model(self) -> str:
        """Forget what ``adaptive`` mode learned (back to the prior box; clears a falsification).
        Returns a line for the log; a no-op in the other modes."""
        if self.config.mode != "adaptive":
            return f"reset_model: nothing to reset in mode {self.config.mode}"
        self.filter.reset_model()
        return "reset_model: back to the prior box " + ", ".join(
            f"{name}={getattr(self.config.params, name)}" for name in ("tau_lo", "tau_hi", "k_lo", "k_hi"))


def _max_slack(slack) -> float:
    try:
        vals = [float(x) for x in (slack if hasattr(slack, "__len__") else [slack])]
    except (TypeError, ValueError):
        return math.nan
    return max(vals) if vals else 0.0
