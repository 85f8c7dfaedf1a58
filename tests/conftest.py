"""Test-wide settings.

Under CI (``CI`` set) hypothesis runs derandomized: the same examples every
run, so a landing never depends on the draw. Locally it explores new ones
(run with more examples via ``SAFEFILTER_HYPOTHESIS_EXAMPLES``) and keeps its
examples in ``~/.cache/safefilter/hypothesis``, not in the checkout.
"""

import os
from pathlib import Path

from hypothesis import settings
from hypothesis.database import DirectoryBasedExampleDatabase

# The example database lives outside the source tree (a test run leaves the checkout clean).
_DATABASE = DirectoryBasedExampleDatabase(str(Path.home() / ".cache" / "safefilter" / "hypothesis"))
settings.register_profile("local", database=_DATABASE)
settings.register_profile("ci", derandomize=True, print_blob=True, database=None)
settings.load_profile("ci" if os.environ.get("CI") else "local")
