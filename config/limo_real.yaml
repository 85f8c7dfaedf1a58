# ROS 2 parameters of the safety_filter node on a real LIMO: a command delay, a second pole, stale
# odometry and a front robot that may brake hard, to a stop.
# ros2 run safefilter safety_filter --ros-args --params-file config/limo_real.yaml
# Preset "real" (docs/presets.md): the learned setup (adaptive, exact rows, the predictive plan,
# recovery) plus the real robot's row on the prior box (docs/design.md section 10): c <= 0 at and
# between samples for every plant of the box,
# every delay in input_delay_lo..hi, a second pole up to tau2_max, odometry up to odom_latency_max
# old (its age is now minus the ego odometry's header stamp: the stamp must be on the node's clock)
# and every front braking at most front_decel_max. Parameters not listed take the preset's values,
# then the defaults (config/limo.yaml lists every one). Measure the bounds on a recorded run with
# `safefilter identify BAG --bounds --out DIR`.
safety_filter:
  ros__parameters:
    preset: "real"
    u_min: 0.0                   # the LIMO may stop: behind a front that may stop, U must hold a stop
    u_max: 0.4
    tau_lo: 0.05                 # s; the box of plants the rows hold for (the preset's, stated: it is the robot's)
    tau_hi: 0.5
    k_lo: 0.8
    k_hi: 2.0
    v_noise_bound: 0.002         # m/s
    p_noise_bound: 0.002         # m
    v_disturbance_bound: 0.0     # m/s per hold: what the delay, pole and age bounds below leave unexplained (none; raise it for other dynamics)
    front_decel_max: 1.5         # m/s^2: the front brakes at most this hard (and stays stopped or drives off)
    input_delay_lo: 0.0          # s: from sending a command to its being in force
    input_delay_hi: 0.1
    tau2_max: 0.05               # s: the speed loop's second pole
    odom_latency_max: 0.06       # s: older ego odometry (or a stamp in the future) is the fallback
    # tick_jitter_max: 0.005     # s: if the node's timer runs its ticks off their dt grid, by at most this (the row then uses the prior box)
    ego_odom_topic: "/limo_1/odometry/filtered"
    front_odom_topic: "/limo_2/odometry/filtered"
    cmd_vel_topic: "/limo_1/cmd_vel"
    arm_topic: "/limo_1/safety_filter/arm"
