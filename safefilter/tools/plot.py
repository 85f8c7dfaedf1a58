"""``safefilter plot BAG --out DIR``: the paper's figures from a bag the node recorded, and
which topics they came from (the bag is read by :func:`safefilter.ros.bag.read_bag`; docs/ros.md).
``safefilter plot BAG --world WORLD.yaml --out DIR``: a run of ``obstacle-sim`` over its world
(:func:`safefilter.ros.bag.read_planar_run`; docs/obstacle.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple

from safefilter.ros.bag import read_bag, read_planar_run
from safefilter.tools.figures import inputs_figure, planar_figure, positions_figure, scan_points_in_world

__all__ = ["BagPlot", "PlanarPlot", "plot_bag", "plot_planar_bag", "plot_main"]


class BagPlot(NamedTuple):
    """What :func:`plot_bag` wrote and from which topics."""

    paths: list
    topics: dict


def plot_bag(path, out_dir, *, diagnostics_topic=None) -> BagPlot:
    """Draw ``control_inputs.png`` and ``positions.png`` (the paper's Fig. 1a/2 layout) from a bag.

    Everything drawn comes from the node's diagnostics (its record of each tick: ``s``,
    ``u``, ``u_nom``, ``p``, ``p_f``), over the armed ticks, with time since arming on the
    axis. The diagnostics topic is the one holding the ``safety_filter`` status unless
    given (:func:`select_topics`).
    """
    run = read_bag(path, diagnostics_topic=diagnostics_topic, need=("diagnostics",))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    armed = run["armed"]
    if not armed.any():
        raise ValueError(f"bag {str(path)!r} holds no armed tick on {run['topics']['diagnostics'].name} "
                         f"(nothing to plot)")
    s = run["s"][armed]
    inputs = inputs_figure(s, (("u (published)", run["u"][armed]), ("u_nom", run["u_nom"][armed])),
                           out_dir / "control_inputs.png", title="Control inputs (recorded; t since arming)")
    positions = positions_figure(s, (("p (ego)", run["p"][armed]),), out_dir / "positions.png",
                                 p_front=run["p_f"][armed], title="Positions (recorded; t since arming)")
    return BagPlot([Path(inputs), Path(positions)], run["topics"])


class PlanarPlot(NamedTuple):
    """What :func:`plot_planar_bag` wrote, from which topics, and the scan points it drew (world frame)."""

    paths: list
    topics: dict
    scan_points: object


def plot_planar_bag(path, world, out_dir, *, sensor_pose=(0.1, 0.0, 0.0), every: float = 1.0) -> PlanarPlot:
    """Draw ``trajectory.png``: the true path and the odometry's over ``world`` (a
    :class:`~safefilter.obstacle.world.World` or its YAML file), the footprint every ``every`` s, and
    one scan every ``every`` s placed with the odometry pose nearest its stamp, as the filter places
    it (``sensor_pose``: the lidar in the base frame; the LIMO's by default)."""
    import numpy as np

    from safefilter.obstacle.params import LIMO_FOOTPRINT, ObstacleParams
    from safefilter.obstacle.world import World

    if not isinstance(world, World):
        world = World.from_yaml(world)
    run = read_planar_run(path)
    odometry = run["odometry"]
    if not len(odometry["t"]) or not run["scans"]:
        raise ValueError(f"bag {str(path)!r} holds no odometry or no scan to draw")
    points, next_time = [], -np.inf
    for scan in run["scans"]:
        if scan[0] < next_time - 1e-9:
            continue
        next_time = scan[0] + every
        pose = odometry["pose"][int(np.argmin(np.abs(odometry["t"] - scan[0])))]
        points.append(scan_points_in_world(scan, pose, sensor_pose))
    points = np.concatenate(points)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    outline = ObstacleParams(footprint=LIMO_FOOTPRINT).outline()
    figure = planar_figure(world, run["truth"], odometry, points, outline, out_dir / "trajectory.png", every=every)
    return PlanarPlot([Path(figure)], run["topics"], points)


def plot_main(argv=None) -> int:
    """``safefilter plot BAG [--diagnostics-topic T] --out DIR``, or ``safefilter plot BAG --world W --out DIR``."""
    ap = argparse.ArgumentParser(prog="safefilter plot", description="Draw the paper's figures from a recorded bag, "
                                 "or (--world) a 2-D run of obstacle-sim over its world.")
    ap.add_argument("bag", help="rosbag2 directory written by the node (record_path), MCAP or sqlite3")
    ap.add_argument("--out", default="out", help="output directory (default: out)")
    ap.add_argument("--diagnostics-topic", help="the node's diagnostics topic (default: the DiagnosticArray topic "
                                                "holding the safety_filter status)")
    ap.add_argument("--world", help="the world YAML of an obstacle-sim run: draw trajectory.png over it")
    ap.add_argument("--sensor-x", type=float, default=0.1, help="with --world: the lidar ahead of base_link, m (default 0.1)")
    args = ap.parse_args(argv)
    try:
        if args.world:
            result = plot_planar_bag(args.bag, args.world, args.out, sensor_pose=(args.sensor_x, 0.0, 0.0))
        else:
            result = plot_bag(args.bag, args.out, diagnostics_topic=args.diagnostics_topic)
    except (ValueError, FileNotFoundError) as exc:
        print(f"safefilter plot: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # rosbags reader errors (not a bag, corrupt)
        print(f"safefilter plot: cannot read {args.bag!r}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    for role, topic in result.topics.items():
        print(f"{role}: {topic}" if isinstance(topic, str) else f"{role}: {topic.name} ({topic.reason})")
    for p in result.paths:
        print(p)
    return 0
