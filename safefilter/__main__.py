"""``python -m safefilter``: the same command line as the ``safefilter`` script."""

import sys

from safefilter.cli import main

if __name__ == "__main__":
    sys.exit(main())
