import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

rclpy = pytest.importorskip("rclpy", reason="ROS 2 tests need rclpy (pip install -e '.[ros]')")
