"""The safety filter node under its original name: :mod:`safefilter.ros.node` (docs/ros.md)."""

from safefilter.ros.node import *  # noqa: F401,F403
from safefilter.ros.node import main

if __name__ == "__main__":
    import sys

    sys.exit(main())
