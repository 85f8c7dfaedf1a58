"""The ROS 2 side: the drop-in safety filter node, its ROS-free logic, inputs and
configuration, the helpers both executables share, the ``limo-sim`` emulator and bags.

Importing this package loads no ROS module: :mod:`safefilter.ros.config`,
:mod:`safefilter.ros.inputs` and :mod:`safefilter.ros.logic` run (and are tested)
without ROS; :mod:`safefilter.ros.node`, :mod:`safefilter.ros.runtime` and
:mod:`safefilter.ros.limo_sim` need rclpy. See docs/ros.md.
"""
