# ROS 2 parameters of the safety_filter node: the paper experiment (Sec. V) on the LIMOs, preset
# "paper" (docs/presets.md), with every parameter listed at its value (the reference list).
# ros2 run safefilter safety_filter --ros-args --params-file config/limo.yaml
# mode "paper" is the paper's switching law (the reference experiment); it ignores
# alpha1, alpha2. It breaks its own constraint on these numbers (the gap closes
# to ~0.6 m): on a robot use mode "hocbf" or "robust" (with the plant box
# tau_lo..k_hi), whose gains alpha1, alpha2 > 0 hold the gap. With both gains 0
# "hocbf" only enforces c'' <= 0, which does not stop an ego already closing in.
safety_filter:
  ros__parameters:
    preset: "paper"              # sets mode and the parameters it names; the values below override it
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
    alpha1: 0.3
    alpha2: 0.3
    nominal: "open_loop"
    tau_lo: -1.0
    tau_hi: -1.0
    k_lo: -1.0
    k_hi: -1.0
    sampling: "continuous"
    invariant: "lag"             # "braking" with sampling "exact": the braking invariant (docs/design.md 4.7)
    v_noise_bound: 0.0
    p_noise_bound: 0.0
    falsify_after: 1             # adaptive: inconsistent samples that falsify the model; 3 drops
                                 # odometry glitches (a wrong plant is flagged later, docs/design.md 6.4)
    v_disturbance_bound: 0.0     # adaptive: m/s per hold the plant may stray from first order (identify --bounds)
    falsify_recovery: "stop"     # adaptive: "relearn": a falsified model learns again with a larger
                                 # disturbance bound instead of the fallback until reset_model (design.md 6.4)
    v_disturbance_max: 0.05      # adaptive, relearn: the largest bound a recovery may set
    horizon: 16                  # nominal "predictive": inputs planned per tick, each held
    block: 8                     # over block ticks (lookahead horizon*block*dt = 12.8 s)
    horizon_margin: 0.02         # m; the plan keeps c <= -horizon_margin
    graded_blocks: 0             # > 0: that many inputs held 1, 2, 4, .. ticks, then blocks of block ticks
    horizon_rows: "gap"          # "rate" with sampling "exact": the plan meets the rows' own rate (README)
    horizon_caution: 0.0         # adaptive: first hold's cost averaged over the learned gain interval
    front_decel_max: 0.0         # m/s^2; > 0: the real robot's row (docs/design.md 10), the front may brake this hard
    input_delay_lo: 0.0          # s; real row: the command delay's interval
    input_delay_hi: 0.0
    tau2_max: 0.0                # s; real row: the largest second pole
    odom_latency_max: 0.0        # s; real row: the oldest odometry accepted
    tick_jitter_max: 0.0         # s; real row: each tick within this of its time on the dt grid (< dt/2)
    mode: "paper"
    backend: "numba"
    ego_odom_topic: "/limo_1/odometry/filtered"
    front_odom_topic: "/limo_2/odometry/filtered"
    cmd_vel_topic: "/limo_1/cmd_vel"
    arm_topic: "/limo_1/safety_filter/arm"
    diagnostics_topic: "/diagnostics"
    arm_gap: -1.0
    input_timeout: 0.5
    fallback_command: 0.0
    front_accel: "zero"
    front_accel_tau: 0.3
    record_path: ""
    publish_on: "timer"          # "ego": publish on receipt of each ego odometry (lowest latency)
    diagnostics_period: 1.0      # s; /diagnostics at once on a level/message change, else this often (0 = every tick)
    executor: "single_threaded"  # or "events" (rclpy.experimental.EventsExecutor, driven by spin_once)
    # dropping the node into a stack (see README, "In the paper's stack" and config/multi_limo.yaml)
    arm_transient_local: false   # true: also receive a latched arm sent before start (then a volatile arm publisher no longer matches)
    nominal_cmd_topic: ""        # "" = the built-in PMP law; else filter the command received here (linear.x; the rest passes through)
    enable_stamped_cmd_vel: false  # TwistStamped in and out (nav2 enable_stamped_cmd_vel, twist_mux use_stamped)
    base_frame_id: "base_link"   # frame_id of stamped commands made by the built-in law or the fallback
    publish_before_arm: true     # false: no command until armed (lets a lower twist_mux priority drive meanwhile)
    active: true                 # false: publish the nominal unfiltered, WARN "filter inactive" (settable at run time)
    front_source: "odometry"     # or "scan": the gap from the ego's lidar (scan_topic)
    scan_topic: "/limo_1/scan"
    scan_half_angle: 0.1         # rad; beams within this of straight ahead
    scan_offset: 0.0             # m; range + scan_offset = p_f - p (limo-sim: front_length/2 = 0.161)
    front_speed_tau: 0.2         # s; low-pass of the front speed estimated from scans
