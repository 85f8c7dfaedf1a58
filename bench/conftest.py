"""pytest configuration for the benchmarks (collected only by ``bench/run.sh``, never by ``pytest tests``)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
