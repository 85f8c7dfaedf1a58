# safety_filter in place of the paper's pmp_controller, in its released stack
# (github.com/Panos20102k/Multi-Limo-Control; README, "In the paper's stack"):
#   ros2 run safefilter safety_filter --ros-args --params-file config/multi_limo.yaml
# The stack's twist_mux keeps its inputs: the approach controller (priority 10), /limo_1/pmp_vel
# (50, the controller: now this node), a stop (100), timeouts 0.5 s. Its arm message, a
# std_msgs/Bool sent once on /limo_1/pmp with default QoS (volatile), arms this node.
safety_filter:
  ros__parameters:
    # the paper's controller model, cost, horizon and bounds (Sec. V)
    tau: 0.3
    k: 1.2
    v_ref: 0.6
    q: 1.0
    r: 0.5
    h: 1.0
    T: 15.0
    dt: 0.1
    delta: 1.0
    xi: 1.0
    u_min: 0.1
    u_max: 0.4
    # preset "robust" (docs/presets.md): exact rows for every plant of the box holding the model
    # (0.3, 1.2) and the paper's plant (0.1, 1.4), and the predictive plan; it keeps c <= 0 where
    # preset "paper" (the paper's switching law) breaks its own constraint on these numbers
    # (gap down to ~0.6 m). The box is the preset's, stated here: it must hold the robot's plant.
    preset: "robust"
    tau_lo: 0.1
    tau_hi: 0.3
    k_lo: 1.2
    k_hi: 1.4
    # the stack's topics: robot_localization's EKF odometry of both LIMOs, the controller's
    # slot of twist_mux, the controller's arm topic
    ego_odom_topic: "/limo_1/odometry/filtered"
    front_odom_topic: "/limo_2/odometry/filtered"
    cmd_vel_topic: "/limo_1/pmp_vel"
    arm_topic: "/limo_1/pmp"
    arm_transient_local: false   # the stack's arm publisher is volatile
    # silent until armed, so twist_mux's approach controller (lower priority) drives meanwhile;
    # armed, a command every tick (the fallback included), so the mux never hands the robot back
    publish_before_arm: false
    input_timeout: 0.5           # = the mux's timeouts
    fallback_command: 0.0        # stop on stale or bad input
    front_source: "odometry"     # the paper sends the front robot's odometry; "scan" uses the lidar
