import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

if os.environ.get("CI"):
    # CI installs the ros extra: a broken ROS install must fail the run, not skip the ROS tests
    import rclpy  # noqa: F401
else:
    rclpy = pytest.importorskip("rclpy", reason="ROS 2 tests need rclpy (pip install -e '.[ros]')")
