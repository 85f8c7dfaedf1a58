"""The test oracle's motion: the unicycle whose wheel speeds follow a first-order lag (exact per step),
its pose integrated by the midpoint rule, from the origin of the base frame."""

import math


def lagged_poses(velocity, phases):
    """The poses ``(x, y, theta)`` after each step of ``phases``: ``(target, duration, step, lag)``
    each, the command ``target = (v, omega)`` held for ``duration`` in steps of ``step`` while the
    velocity, from ``velocity``, follows it with the time constant ``lag``."""
    x = y = theta = 0.0
    v, omega = velocity
    for target, duration, step, lag in phases:
        for _ in range(int(round(duration / step))):
            decay = math.exp(-step / lag)
            v_next = target[0] + (v - target[0]) * decay
            omega_next = target[1] + (omega - target[1]) * decay
            mid_theta = theta + 0.5 * step * (omega + omega_next) / 2
            x += step * 0.5 * (v + v_next) * math.cos(mid_theta)
            y += step * 0.5 * (v + v_next) * math.sin(mid_theta)
            theta += step * 0.5 * (omega + omega_next)
            v, omega = v_next, omega_next
            yield x, y, theta
