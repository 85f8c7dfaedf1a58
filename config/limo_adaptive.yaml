# ROS 2 parameters of the safety_filter node: the ego LIMO learns its own plant online and plans ahead.
# ros2 run safefilter safety_filter --ros-args --params-file config/limo_adaptive.yaml
# Preset "learned" (docs/presets.md): mode "adaptive" with exact rows (c <= 0 at and between samples
# for every plant of the learned set, docs/design.md sections 4-6) and the predictive plan with the
# settings measured best. Parameters not listed take the preset's values, then the defaults
# (config/limo.yaml lists every one). The set starts as the prior box tau_lo..k_hi below: the plant
# must be inside it; the noise bounds must cover the odometry's noise AND its timing against the
# control tick, or the true plant can be falsified (measure both on a recorded run with
# `safefilter identify BAG --noise-bound W --out DIR`, which also fits tau, k).
safety_filter:
  ros__parameters:
    preset: "learned"
    tau: 0.3                     # the model before any data; adaptive mode plans on its estimate
    k: 1.2
    u_min: 0.0                   # the LIMO may stop: some input always holds the gap
    u_max: 0.4
    tau_lo: 0.05                 # s; the prior box of the plant (the preset's, stated: it is the robot's)
    tau_hi: 0.5
    k_lo: 0.8
    k_hi: 2.0
    v_noise_bound: 0.002         # m/s
    p_noise_bound: 0.002         # m
    falsify_after: 3             # drop up to 2 odometry glitches (a wrong plant is flagged later: docs/design.md 6.4)
    v_disturbance_bound: 0.0     # m/s per hold: a delay or a second pole (measure it: identify --bounds)
    falsify_recovery: "relearn"  # a falsified model: the prior box again with a larger disturbance bound
    v_disturbance_max: 0.1       # m/s per hold: beyond it a falsification stops the robot until reset_model
    ego_odom_topic: "/limo_1/odometry/filtered"
    front_odom_topic: "/limo_2/odometry/filtered"
    cmd_vel_topic: "/limo_1/cmd_vel"
    arm_topic: "/limo_1/safety_filter/arm"
