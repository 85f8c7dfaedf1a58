# ROS 2 parameters of the obstacle_filter node on a LIMO in differential-drive mode.
# ros2 run safefilter obstacle_filter --ros-args --params-file config/obstacle_filter.yaml
# Between nav2 (controller -> velocity smoother) and the base, in place of or in front of
# nav2's collision monitor: the command on cmd_vel_in_topic comes out on cmd_vel_out_topic,
# changed as little as needed to keep the footprint `margin` clear of every scan point.
# The math and every margin: docs/design.md section 11; the user page: docs/obstacle.md.
obstacle_filter:
  ros__parameters:
    # --- the problem (safefilter.obstacle.ObstacleParams) ---
    dt: 0.05                 # [s] period of the commands in (nav2's controller_frequency 20 Hz)
    look_ahead: 0.08         # [m] the point ahead of base_link whose distance the rows keep
    rear_look_ahead: 0.08    # [m] a second point behind base_link: two discs of 0.137 m cover the
                             #     LIMO's halves (0: one disc of 0.283 m around look_ahead)
    # nav2's footprint convention; the LIMO body is 0.322 m x 0.220 m around base_link
    footprint: "[[0.161, 0.11], [0.161, -0.11], [-0.161, -0.11], [-0.161, 0.11]]"
    radius: 0.2              # [m] used only when footprint is ""
    margin: 0.03             # [m] clearance kept between the footprint and any scan point
    v_min: -0.3              # [m/s] reverse allowed down to this (must be <= 0)
    v_max: 0.5               # [m/s]
    omega_max: 1.0           # [rad/s]
    tau_min: 0.02            # [s] the wheels' first-order lag: its time constant lies in
    tau_max: 0.15            # [s]   [tau_min, tau_max] (identify it: safefilter identify)
    range_noise: 0.03        # [m] bound on a beam's range error (EAI X2L: ~2 cm)
    velocity_noise: 0.02     # [m/s] bound on the odometry's velocity error
    obstacle_speed: 0.0      # [m/s] bound on moving obstacles' speed (people: ~1.0); 0: static
    static_window: 1.0       # [s] with obstacle_speed > 0: points that match the scans 1/3, 2/3 and
                             #     1 window ago are static, the others get the moving margin (0: all do)
    static_tolerance: 0.06   # [m] range noise + odometry drift over the window
    moving_extent: 0.4       # [m] points this near a point seen moving are moving too
    escape_horizon: 1.0      # [s] moving points predicted at their velocity seen over the scans, else as coming at
                             #     the robot at obstacle_speed: when the command,
                             #     held this long, lets one reach the robot, the nearest command that does not (every
                             #     margin kept); when no command keeps every moving margin, the one (of those that keep
                             #     the static margins) that keeps the most clearance over this long (0: off)
    sectors: 64              # rows: at most one per sector of directions (<= 64, a multiple of 4; of 8 with two discs)
    max_invalid_fraction: 0.5  # more NaN / below-range_min beams than this: the stop
    omega_scale: 0.3         # [m] the projection minimises (v - v_nom)^2 + (omega_scale*(omega - omega_nom))^2:
                             #     smaller turns rather than slows by an obstacle (fewer deadlocks)
    # --- the node (nav2 collision monitor's names) ---
    cmd_vel_in_topic: "cmd_vel_smoothed"
    cmd_vel_out_topic: "cmd_vel"
    enable_stamped_cmd_vel: false
    base_frame_id: "base_link"
    source_type: "scan"      # "scan": scan_topic (LaserScan); "pointcloud": pointcloud_topic (PointCloud2)
    scan_topic: "scan"
    pointcloud_topic: "pointcloud"  # a 3-D lidar or depth camera, in the sensor's frame (sensor_* below)
    min_height: 0.05         # [m] pointcloud: points between these heights above base_link are obstacles
    max_height: 0.5
    pointcloud_beams: 1440   # pointcloud: bins of the virtual scan; binning moves a point by <= 2 r sin(pi / (2 beams))
                             #     (2.2 mm at 1 m): range_noise must cover it
    pointcloud_range_max: 10.0  # [m] pointcloud: farther points are dropped
    odom_topic: "odom"
    source_timeout: 0.2      # [s] scan (or odometry) older than this: the stop
    sensor_x: 0.1            # [m] lidar position in base_link (no tf lookup)
    sensor_y: 0.0
    sensor_yaw: 0.0
    sensor_z: 0.0            # [m] pointcloud: the sensor's height above base_link (mounted level)
    enabled: true            # false (or ~/enable false): commands pass unchanged
    diagnostics_topic: "/diagnostics"
