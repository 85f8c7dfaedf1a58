"""``safefilter plot BAG --out DIR``: the paper's figures from a bag the node recorded, and
which topics they came from (the bag is read by :func:`safefilter.ros.bag.read_bag`; docs/ros.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple

from safefilter.ros.bag import read_bag
from safefilter.tools.figures import inputs_figure, positions_figure

__all__ = ["BagPlot", "plot_bag", "plot_main"]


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


def plot_main(argv=None) -> int:
    """``safefilter plot BAG [--diagnostics-topic T] --out DIR``."""
    ap = argparse.ArgumentParser(prog="safefilter plot", description="Draw the paper's figures from a recorded bag.")
    ap.add_argument("bag", help="rosbag2 directory written by the node (record_path), MCAP or sqlite3")
    ap.add_argument("--out", default="out", help="output directory (default: out)")
    ap.add_argument("--diagnostics-topic", help="the node's diagnostics topic (default: the DiagnosticArray topic "
                                                "holding the safety_filter status)")
    args = ap.parse_args(argv)
    try:
        result = plot_bag(args.bag, args.out, diagnostics_topic=args.diagnostics_topic)
    except (ValueError, FileNotFoundError) as exc:
        print(f"safefilter plot: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # rosbags reader errors (not a bag, corrupt)
        print(f"safefilter plot: cannot read {args.bag!r}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    for role, topic in result.topics.items():
        print(f"{role}: {topic.name} ({topic.reason})")
    for p in result.paths:
        print(p)
    return 0
