"""Test-wide settings.

Under pytest-xdist (the README's test command runs two workers) each worker's ROS 2 tests
get their own domain ids: worker ``gwN`` adds ``30 N`` to ``SAFEFILTER_TEST_DOMAIN_OFFSET``
(tests/ros/dds/helpers.py; the tests' own ids span 60-81).

Under CI (``CI`` set) hypothesis runs derandomized: the same examples every
run, so a landing never depends on the draw. Locally it explores new ones
(run with more examples via ``SAFEFILTER_HYPOTHESIS_EXAMPLES``) and keeps its
examples in ``~/.cache/safefilter/hypothesis``, not in the checkout.
"""

import os
from pathlib import Path

from hypothesis import settings
from hypothesis.database import DirectoryBasedExampleDatabase

_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
if _WORKER.startswith("gw") and _WORKER[2:].isdigit():
    _offset = int(os.environ.get("SAFEFILTER_TEST_DOMAIN_OFFSET", "0")) + 30 * int(_WORKER[2:])
    os.environ["SAFEFILTER_TEST_DOMAIN_OFFSET"] = str(_offset)

# The example database lives outside the source tree (a test run leaves the checkout clean).
_DATABASE = DirectoryBasedExampleDatabase(str(Path.home() / ".cache" / "safefilter" / "hypothesis"))
settings.register_profile("local", database=_DATABASE)
settings.register_profile("ci", derandomize=True, print_blob=True, database=None)
settings.load_profile("ci" if os.environ.get("CI") else "local")
