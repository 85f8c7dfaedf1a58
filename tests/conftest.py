"""Test-wide settings.

Under CI (``CI`` set) hypothesis runs derandomized: the same examples every
run, so a landing never depends on the draw. Locally it explores new ones
(run with more examples via ``SAFEFILTER_HYPOTHESIS_EXAMPLES``).
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
