"""Who closed the gap: the filter layer's runs that the study counted as collisions, replayed, with
the robot's and the moving disc's speeds toward each other over the first hold with a contact
(docs/obstacle.md, "What this shows").

    python research/obstacle_impacts.py 33:teleop 33:direct 33:tight 88:goal 136:goal

Each argument is ``world:driver`` of ``safefilter obstacle-study`` (the same seeds), or
``world:driver:seed`` for the study's worlds of another ``seed``. The closing
speeds are along the line from the robot's centre to the disc's at the start of that hold:
the robot's from its measured heading and speed, the disc's from its motion over the hold.
"""

import math
import sys

import numpy as np

from safefilter.obstacle import emulator as _emulator
from safefilter.obstacle import study
from safefilter.obstacle.world import random_world

_step = _emulator.Emulator.step


def step(self, command):
    pose, velocity, t0 = self.pose.copy(), self.velocity.copy(), self.time
    hit = _step(self, command)
    moving = [disc for disc in self.world.discs if disc.to is not None and disc.speed > 0.0]
    if hit and moving and getattr(self, "impact", None) is None:
        disc = moving[0]
        start, end = np.array(disc.position(t0)), np.array(disc.position(self.time))
        toward = (start - pose[:2]) / np.linalg.norm(start - pose[:2])
        robot = np.array([math.cos(pose[2]), math.sin(pose[2])]) * velocity[0]
        self.impact = dict(time=t0, v=float(velocity[0]), omega=float(velocity[1]),
                           robot_closing=float(robot @ toward),
                           disc_closing=float(-(end - start) / (self.time - t0) @ toward))
    return hit


if __name__ == "__main__":
    _emulator.Emulator.step = step
    print("| world | driver | time [s] | v [m/s] | omega [rad/s] | robot closing [m/s] | disc closing [m/s] |")
    print("|---|---|---|---|---|---|---|")
    for arg in sys.argv[1:]:
        world_index, driver, *rest = arg.split(":")
        world_index, seed = int(world_index), int(rest[0]) if rest else 0
        world = random_world(np.random.default_rng([seed, world_index]))
        seen = {}
        original = _emulator.Emulator.__init__

        def init(self, *args, **kwargs):
            original(self, *args, **kwargs)
            self.impact = None
            seen["emulator"] = self

        _emulator.Emulator.__init__ = init
        try:
            study.run("filter", driver, world, world_index,
                      seed=1000 * world_index + 10 * study.DRIVERS.index(driver) + 7919 * seed)
        finally:
            _emulator.Emulator.__init__ = original
        impact = seen["emulator"].impact
        if impact is None:
            print(f"| {world_index} | {driver} | no contact with the moving disc | | | | |")
            continue
        print(f"| {world_index} | {driver} | {impact['time']:.2f} | {impact['v']:+.3f} | {impact['omega']:+.2f} "
              f"| {impact['robot_closing']:+.3f} | {impact['disc_closing']:+.3f} |")
