"""The names shared across safefilter, in one place.

Imports nothing heavy (no numba, no ROS), so every module can use it: the
compiled kernels, the filter, the simulation, the node logic and the CLI.
A new mode, backend or status is added here and nowhere else.
"""

from __future__ import annotations

# Status codes of a projection / a filter tick (safefilter.core, safefilter.qp).
OPTIMAL = 0  #: the exact projection
RELAXED = 1  #: rows and bounds have no common point; the least-violating command
INVALID_INPUT = 2  #: non-finite or inconsistent input; the documented fallback
INACCURATE = 3  #: OSQP only: its point misses a row by more than the contract
STATUS_NAMES = {OPTIMAL: "OPTIMAL", RELAXED: "RELAXED", INVALID_INPUT: "INVALID_INPUT", INACCURATE: "INACCURATE"}

# Levels of diagnostic_msgs/DiagnosticStatus, used by the node logic without ROS.
OK, WARN, ERROR = 0, 1, 2

#: Filter modes (``CruiseFilter(mode=...)``); the first is the default.
MODES = ("hocbf", "paper", "robust", "adaptive")
#: Projection backends; the first is the default.
BACKENDS = ("numba", "osqp")
#: Constraint rows (``CruiseParams.sampling``): the continuous-time HOCBF
#: condition at the tick, or rows on the exact zero-order-hold map.
SAMPLINGS = ("continuous", "exact")
#: The invariant the exact rows keep (``CruiseParams.invariant``, docs/design.md sections 4 and 4.7): the lag's
#: ``H = c + tau*xi*(v - v_f) <= 0``, or the states from which holding ``u_min`` keeps ``c <= 0``.
INVARIANTS = ("lag", "braking")
#: The predictive nominal's constraint at block ends (CruiseParams.horizon_rows, docs/design.md section 2.1).
HORIZON_ROWS = ("gap", "lead", "rate")
#: What ``adaptive`` mode does when no plant of the prior explains the data (``CruiseParams.falsify_recovery``,
#: docs/design.md 6.4): latch and send the fallback until ``reset_model``, or learn again from the prior
#: box with a larger disturbance bound.
FALSIFY_RECOVERIES = ("stop", "relearn")
#: Nominal laws (``CruiseParams.nominal``).
NOMINAL_VARIANTS = ("open_loop", "receding", "predictive")
#: Front-car motion profiles (``FrontCar.profile``).
FRONT_PROFILES = ("constant", "braking", "stop_and_go")
#: Node: how the front car's acceleration ``a_f`` is obtained.
FRONT_ACCEL = ("zero", "estimate")
#: Node: what triggers a control tick.
PUBLISH_ON = ("timer", "ego", "nominal")
#: Node: where the front robot's gap and speed come from.
FRONT_SOURCES = ("odometry", "scan")
#: Node: the rclpy executor.
EXECUTORS = ("single_threaded", "events")

#: Default topics of the node and of ``limo-sim`` (the paper's two-LIMO stack).
DEFAULT_TOPICS = {
    "ego_odom_topic": "/limo_1/odometry/filtered",
    "front_odom_topic": "/limo_2/odometry/filtered",
    "cmd_vel_topic": "/limo_1/cmd_vel",
    "arm_topic": "/limo_1/safety_filter/arm",
    "diagnostics_topic": "/diagnostics",
    "scan_topic": "/limo_1/scan",
}

#: The name of the node's DiagnosticStatus.
DIAGNOSTIC_NAME = "safety_filter"
