"""Test-wide settings.

Under pytest-xdist (the README's test command runs two workers) each worker's ROS 2 tests
get their own domain ids: worker ``gwN`` adds ``30 N`` to ``SAFEFILTER_TEST_DOMAIN_OFFSET``
(tests/ros/dds/helpers.py; the tests' own ids span 60-81).

With two or more workers on the whole suite the controller first compiles the cruise families
the tests use, on one process per worker (tests/compile_ahead.py), so that no family is compiled
twice at once.

Under CI (``CI`` set) hypothesis runs derandomized: the same examples every
run, so a landing never depends on the draw. Locally it explores new ones
(run with more examples via ``SAFEFILTER_HYPOTHESIS_EXAMPLES``) and keeps its
examples in ``~/.cache/safefilter/hypothesis``, not in the checkout.
"""

import os
import subprocess
import sys
import time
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


def _runs_the_whole_suite(config) -> bool:
    """Whether the run's arguments include this folder itself (the README's command, or the
    ``testpaths`` default): a run of some files compiles only what those files need."""
    here = Path(__file__).resolve().parent
    return any(Path(arg.split("::")[0]).resolve() == here for arg in config.args)


def pytest_configure(config):
    workers = getattr(config.option, "numprocesses", None)  # pytest-xdist's -n
    if (_WORKER or not isinstance(workers, int) or workers < 2 or config.option.collectonly
            or not _runs_the_whole_suite(config)):
        return
    script = Path(__file__).with_name("compile_ahead.py")
    sys.stderr.write(f"compiling the cruise families the tests use, once each, in {workers} processes "
                     "(minutes on an empty numba cache, seconds on a warm one)\n")
    sys.stderr.flush()
    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, str(script), str(workers)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    failed = []
    try:
        _, err = proc.communicate(timeout=1800)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    if proc.returncode != 0:
        failed.append(err.strip().splitlines()[-1:] or [f"exit code {proc.returncode}"])
    # not an error: a family that is not compiled here is compiled by the first test that needs it
    line = f"compiled the cruise families ahead in {workers} processes: {time.monotonic() - start:.0f} s"
    if failed:
        line += f" (some failed: {failed})"
    sys.stderr.write(line + "\n")
