# ROS 2 parameters of the safety_filter node: the ego LIMO learns its own plant online and plans ahead.
# ros2 run safefilter safety_filter --ros-args --params-file config/limo_adaptive.yaml
# Parameters not listed take their defaults (config/limo.yaml lists every one).
# mode "adaptive" + sampling "exact": c <= 0 at and between samples for every plant of the learned
# set, which starts as the prior box tau_lo..k_hi below (docs/design.md, sections 4-6). The plant
# must be inside that box; the noise bounds must cover the odometry's noise AND its timing against
# the control tick, or the true plant can be falsified (measure both on a recorded run with
# `safefilter identify BAG --noise-bound W --out DIR`, which also fits tau, k).
# The nominal law is the predictive plan with the settings measured best on the random family
# (README, "The predictive nominal": median J/J* 1.059, p90 1.177 over 600 runs).
safety_filter:
  ros__parameters:
    tau: 0.3                     # the model before any data; adaptive mode plans on its estimate
    k: 1.2
    u_min: 0.0                   # the LIMO may stop: some input always holds the gap
    u_max: 0.4
    mode: "adaptive"
    sampling: "exact"
    alpha1: 30.0                 # gain of the exact rows (safe for any gain; the rate is a cost)
    tau_lo: 0.05                 # s; the prior box of the plant
    tau_hi: 0.5
    k_lo: 0.8
    k_hi: 2.0
    v_noise_bound: 0.002         # m/s
    p_noise_bound: 0.002         # m
    falsify_after: 3             # drop up to 2 odometry glitches (a wrong plant is flagged later: README)
    nominal: "predictive"
    horizon: 16
    block: 16
    graded_blocks: 1             # inputs held 1, 1, 2, 4, 8 ticks, then 16: to the end of T
    horizon_rows: "rate"         # the plan meets the exact rows' own rate: the rows do not brake it
    horizon_margin: 0.0
    horizon_caution: 1.0         # cautious first hold while the gain interval is wide
    ego_odom_topic: "/limo_1/odometry/filtered"
    front_odom_topic: "/limo_2/odometry/filtered"
    cmd_vel_topic: "/limo_1/cmd_vel"
    arm_topic: "/limo_1/safety_filter/arm"
