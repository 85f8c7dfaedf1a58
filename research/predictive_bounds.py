"""The oracle runs and cost floors of the predictive nominal, from the command line.

    python research/predictive_bounds.py --help

The code is the test oracle :mod:`tests.cruise.predictive_oracle` (the tests hold it to the
shipped tick); this is its command line, run from the repository root. docs/results.md
quotes its tables.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.cruise.predictive_oracle import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
