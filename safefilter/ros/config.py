"""The ``safety_filter`` node's configuration: every parameter, declared once.

:class:`NodeConfig` holds the :class:`~safefilter.cruise.params.CruiseParams` fields
(``params``) and the node's own parameters, each declared with
:func:`safefilter.parameters.parameter` (unit, check, description, start-up only).
The node declares its ROS parameters from :func:`node_parameter_specs`; the
README's table and the YAML tests read the same declarations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from safefilter.names import BACKENDS, DEFAULT_TOPICS, EXECUTORS, FRONT_ACCEL, FRONT_SOURCES, MODES, PUBLISH_ON
from safefilter.cruise.params import CruiseParams
from safefilter.cruise.presets import PRESETS, check_mode, mode_defaults, preset_values
from safefilter.parameters import parameter, parameter_specs, require_finite, validate_fields

__all__ = ["BOX_FIELDS", "NodeConfig", "node_parameter_specs"]

#: The robust box: ``None`` in CruiseParams ("the model value") is ``-1`` (any value < 0) as a ROS parameter.
BOX_FIELDS = ("tau_lo", "tau_hi", "k_lo", "k_hi")


@dataclass(frozen=True)
class NodeConfig:
    """Everything the node is configured with; validated on construction (``ValueError`` naming the field).

    ``params`` holds the :class:`CruiseParams` fields; the other fields are
    the node's own, each declared once with unit, check and description
    (:func:`node_parameter_specs` lists both kinds, as the node declares them).
    ``publish_on = "ego"``: tick on receipt of each ego odometry; the ``1/dt``
    timer then only publishes the fallback while the ego odometry is missing
    or stale (:meth:`SafetyLogic.ego_timed_out`). ``/diagnostics`` goes out at
    once when the level or the message changes, otherwise at most every
    ``diagnostics_period`` (:class:`DiagnosticsThrottle`). ``publish_on = "nominal"``: the same on
    receipt of each external nominal command (:meth:`SafetyLogic.nominal_timed_out`).
    ``front_source = "scan"``: the front robot from :class:`~safefilter.ros.inputs.ScanFront`.
    """

    params: CruiseParams = field(default_factory=CruiseParams)
    preset: str = parameter("", check="choice", choices=("", *PRESETS), startup_only=True,
                            description="a recommended setup (docs/presets.md): sets mode and the parameters it names; "
                            "parameters given explicitly override it (empty: none, the declared defaults)")
    mode: str = parameter(MODES[0], check="choice", choices=MODES,
                          description="filter mode: hocbf (the model), robust (the plant box tau_lo..k_hi), paper (the paper's switching law), adaptive (learns the plant within the box tau_lo..k_hi)")
    backend: str = parameter(BACKENDS[0], check="choice", choices=BACKENDS,
                             description="projection backend: numba (compiled, exact) or osqp (cross-check)")
    ego_odom_topic: str = parameter(DEFAULT_TOPICS["ego_odom_topic"], check="topic", startup_only=True,
                                    description="ego odometry (nav_msgs/Odometry)")
    front_odom_topic: str = parameter(DEFAULT_TOPICS["front_odom_topic"], check="topic", startup_only=True,
                                      description="front robot odometry (nav_msgs/Odometry)")
    cmd_vel_topic: str = parameter(DEFAULT_TOPICS["cmd_vel_topic"], check="topic", startup_only=True,
                                   description="the safe command (geometry_msgs/Twist, linear.x)")
    arm_topic: str = parameter(DEFAULT_TOPICS["arm_topic"], check="topic", startup_only=True,
                               description="std_msgs/Bool: true arms at the next tick (s = 0 there), false disarms")
    diagnostics_topic: str = parameter(DEFAULT_TOPICS["diagnostics_topic"], check="topic", startup_only=True,
                                       description="diagnostic_msgs/DiagnosticArray output")
    arm_gap: float = parameter(-1.0, unit="m", check="finite",
                               description="arm automatically once p_f - p <= arm_gap (<= 0: off)")
    input_timeout: float = parameter(0.5, unit="s", check="positive",
                                     description="an input older than this (node clock, since receipt) is stale: fallback + ERROR")
    fallback_command: float = parameter(0.0, unit="m/s", check="finite",
                                        description="command sent before arming and on bad input (0 = stop)")
    front_accel: str = parameter(FRONT_ACCEL[0], check="choice", choices=FRONT_ACCEL,
                                 description="front acceleration a_f: zero, or estimate (low-pass finite difference of the front speed)")
    front_accel_tau: float = parameter(0.3, unit="s", check="positive", description="low-pass time constant of the a_f estimate")
    record_path: str = parameter("", check="string", startup_only=True,
                                 description="rosbag2 MCAP bag of inputs, commands and diagnostics (empty: off)")
    publish_on: str = parameter(PUBLISH_ON[0], check="choice", choices=PUBLISH_ON, startup_only=True,
                                description="tick on the 1/dt timer, or on receipt of each ego odometry, or of each nominal command")
    diagnostics_period: float = parameter(1.0, unit="s", check="nonnegative",
                                          description="diagnostics at once on a level/message change, else this often (0: every tick)")
    executor: str = parameter(EXECUTORS[0], check="choice", choices=EXECUTORS, startup_only=True,
                              description="rclpy executor (events: EventsExecutor driven by spin_once)")
    # -- dropping the node into an existing stack (twist_mux, nav2, the paper's stack)
    arm_transient_local: bool = parameter(False, check="bool", startup_only=True,
                                          description="arm subscription transient local: receives a latched arm sent before the node "
                                          "started, but no longer matches a volatile publisher (false: volatile, matches both)")
    nominal_cmd_topic: str = parameter("", check="string", startup_only=True,
                                       description="filter the latest command received here (its linear.x is u_nom, every other "
                                       "field passes through); empty: the built-in PMP law")
    enable_stamped_cmd_vel: bool = parameter(False, check="bool", startup_only=True,
                                             description="geometry_msgs/TwistStamped in (nominal) and out; the output copies the "
                                             "nominal's header")
    base_frame_id: str = parameter("base_link", check="string",
                                   description="frame_id of stamped commands not made from a nominal (built-in law, fallback)")
    publish_before_arm: bool = parameter(True, check="bool",
                                         description="publish the fallback before arming (false: nothing until armed; armed, "
                                         "every tick publishes, fallback included)")
    active: bool = parameter(True, check="bool",
                             description="false: publish the nominal unfiltered (WARN filter inactive); arming and input "
                             "checks unchanged")
    front_source: str = parameter(FRONT_SOURCES[0], check="choice", choices=FRONT_SOURCES, startup_only=True,
                                  description="the front robot from its odometry, or from a LaserScan (gap: nearest return ahead)")
    scan_topic: str = parameter(DEFAULT_TOPICS["scan_topic"], check="topic", startup_only=True,
                                description="sensor_msgs/LaserScan of the ego's lidar (front_source: scan)")
    scan_half_angle: float = parameter(0.1, unit="rad", check="positive",
                                       description="beams within this angle of straight ahead see the front robot (<= pi)")
    scan_offset: float = parameter(0.0, unit="m", check="finite",
                                   description="added to the nearest range to give the gap p_f - p (lidar ahead of the ego's "
                                   "reference point, plus the front robot's rear to its reference point)")
    front_speed_tau: float = parameter(0.2, unit="s", check="positive",
                                       description="low-pass time constant of the front speed estimated from scans")
    #: The flat parameter values this config was built from (robust box as given, -1 = the
    #: model value), so that a change keeps every parameter it does not touch.
    source_values: dict | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.params, CruiseParams):
            raise ValueError(f"params must be a CruiseParams, got {type(self.params).__name__}")
        validate_fields(self)
        check_mode(self.params, self.mode)  # adaptive without exact rows: refused
        if self.publish_on == "nominal" and not self.nominal_cmd_topic:
            raise ValueError("publish_on 'nominal' needs a nominal_cmd_topic (the command to filter)")
        if self.scan_half_angle > math.pi:
            raise ValueError(f"scan_half_angle must be in (0, pi] rad, got {self.scan_half_angle!r}")

    @classmethod
    def parameter_defaults(cls, preset: str = "", mode: str | None = None) -> dict:
        """Every node parameter (``CruiseParams`` fields first) with its default value (the robust
        box: ``-1.0``, meaning "the model value"), under ``preset`` and ``mode`` (default: the
        preset's): the preset's values, and the mode's own defaults (:func:`mode_defaults`)."""
        defaults = {name: spec["default"] for name, spec in node_parameter_specs().items()}
        base = preset_values(preset) if preset else {}
        mode = base.get("mode", defaults["mode"]) if mode is None else mode
        return {**defaults, **mode_defaults(mode), **base, "preset": preset, "mode": mode}

    @classmethod
    def from_values(cls, values: dict) -> "NodeConfig":
        """Build from a flat ``{parameter: value}`` dict; a missing name takes its default under the
        given ``preset`` and ``mode`` (:meth:`parameter_defaults`)."""
        unknown = set(values) - set(node_parameter_specs())
        if unknown:
            raise ValueError(f"unknown parameter(s): {sorted(unknown)}")
        preset = values.get("preset", "")
        if preset != "" and preset not in PRESETS:
            raise ValueError(f"preset must be one of {('', *PRESETS)}, got {preset!r}")
        defaults = cls.parameter_defaults(preset, values.get("mode"))
        merged = {**defaults, **values}
        source = dict(merged)
        cp = {}
        for name in CruiseParams.field_names():
            value = merged.pop(name)
            if name in BOX_FIELDS:
                value = require_finite(name, value)
                value = None if value < 0.0 else value
            cp[name] = value
        return cls(params=CruiseParams(**cp), source_values=source, **merged)

    def values(self) -> dict:
        """The flat parameter dict (inverse of :meth:`from_values`): the values it was built
        from when it was, else derived from the fields (the box as numbers)."""
        if self.source_values is not None:
            return dict(self.source_values)
        out = {name: getattr(self.params, name) for name in CruiseParams.field_names()}
        for f in fields(self):
            if f.name not in ("params", "source_values"):
                out[f.name] = getattr(self, f.name)
        return out

    def with_changes(self, changes: dict) -> "NodeConfig":
        """A validated copy with some parameters changed and every other one kept;
        start-up-only ones are refused."""
        specs = node_parameter_specs()
        current = self.values()
        for name, value in changes.items():
            if name in specs and specs[name]["startup_only"] and value != current.get(name):
                raise ValueError(f"{name} can only be set at start-up (restart the node to change it)")
        return NodeConfig.from_values({**current, **changes})


def node_parameter_specs() -> dict:
    """Every node parameter in declaration order (``CruiseParams`` fields first), as
    ``{name: {"default", "unit", "description", "check", "choices", "startup_only"}}``.
    The robust box's default is ``-1.0`` (a ROS parameter has no None)."""
    specs = parameter_specs(CruiseParams)
    for name in BOX_FIELDS:
        specs[name] = {**specs[name], "default": -1.0}
    specs.update(parameter_specs(NodeConfig))
    return specs
