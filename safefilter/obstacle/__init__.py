"""The planar obstacle filter: a unicycle kept clear of the lidar's points (docs/obstacle.md, docs/design.md).

``ObstacleParams`` (:mod:`.params`) declares the problem, :mod:`.tick` holds the compiled
scan reduction and tick, ``ObstacleFilter`` (:mod:`.filter`) is the loop's entry from Python.
The emulator and the study against nav2's collision monitor are in :mod:`.world`,
:mod:`.emulator`, :mod:`.baselines` and :mod:`.study`.
"""

from safefilter.obstacle.params import LIMO_FOOTPRINT, ObstacleParams, parse_footprint

__all__ = ["LIMO_FOOTPRINT", "ObstacleParams", "parse_footprint", "ObstacleFilter"]


def __getattr__(name):
    # the filter compiles kernels on import: only when asked for
    if name == "ObstacleFilter":
        from safefilter.obstacle.filter import ObstacleFilter

        return ObstacleFilter
    raise AttributeError(name)
