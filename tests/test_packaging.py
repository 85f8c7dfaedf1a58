"""The installed layout `ros2 run` relies on, checked without ros2cli (not on PyPI).

`ros2 run PKG EXE` finds PKG's prefix through the ament index
(`share/ament_index/resource_index/packages/PKG` under a folder of
`AMENT_PREFIX_PATH`) and executes `<prefix>/lib/PKG/EXE`. We build the wheel,
install it into an empty prefix, resolve it with `ament_index_python` (what
ros2cli uses) and start that executable as ros2 run would.
"""

from __future__ import annotations

import importlib
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


#: Not the ROS tests' domains (tests/ros), shifted like theirs (tests/ros/helpers.py).
DOMAIN = 60 + int(os.environ.get("SAFEFILTER_TEST_DOMAIN_OFFSET", "0"))

# What a build of the checkout must not see or produce in the tree.
_NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "__pycache__", ".hypothesis",
                                     ".pytest_cache", ".benchmarks", "out", "*.nbi", "*.nbc")


def _importorskip_unless_ci(name):
    """Under CI the ros extra is installed: a missing or broken module fails instead of skipping."""
    if os.environ.get("CI"):
        return importlib.import_module(name)
    return pytest.importorskip(name)


@pytest.fixture(scope="module")
def installed_prefix(tmp_path_factory):
    wheels = tmp_path_factory.mktemp("wheel")
    prefix = tmp_path_factory.mktemp("prefix")
    entries_before = set(os.listdir(ROOT))
    # build from a copy: setuptools writes build/ and *.egg-info next to the sources it builds
    source = tmp_path_factory.mktemp("source") / "safefilter"
    shutil.copytree(ROOT, source, ignore=_NOT_SOURCE)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(source)],
                   check=True, timeout=600)
    wheel = next(wheels.glob("safefilter-*.whl"))
    own_script = Path(sys.executable).parent / "safefilter"
    had_script = own_script.exists()
    # --ignore-installed: without it pip would first uninstall the safefilter of this environment
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--ignore-installed",
                    "--prefix", str(prefix), str(wheel)], check=True, timeout=600)
    assert own_script.exists() == had_script, "installing into the prefix touched this environment"
    _CHECKOUT_ENTRIES[:] = [entries_before, set(os.listdir(ROOT))]
    return prefix


_CHECKOUT_ENTRIES: list = []  # top-level entries of the checkout before and after the build


def test_building_and_installing_leave_the_checkout_as_it_was(installed_prefix):
    before, after = _CHECKOUT_ENTRIES
    assert after == before, f"the build wrote into the source tree: {sorted(after - before)}"


def test_hypothesis_keeps_its_examples_outside_the_checkout():
    from hypothesis import settings

    database = settings().database
    path = getattr(database, "path", None)
    assert database is None or (path is not None and not Path(path).resolve().is_relative_to(ROOT))


def test_ament_index_finds_the_package_and_its_files(installed_prefix, monkeypatch):
    ament_index_python = _importorskip_unless_ci("ament_index_python")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(installed_prefix))
    prefix = Path(ament_index_python.get_package_prefix("safefilter"))
    assert prefix == installed_prefix
    share = Path(ament_index_python.get_package_share_directory("safefilter"))
    assert (share / "package.xml").read_text().count("<name>safefilter</name>") == 1
    assert "safety_filter:" in (share / "config" / "limo.yaml").read_text()
    assert "/limo_1/pmp_vel" in (share / "config" / "multi_limo.yaml").read_text()
    executable = prefix / "lib" / "safefilter" / "safety_filter"
    assert executable.is_file() and os.access(executable, os.X_OK)


def test_the_ros2_run_executable_starts_the_node(installed_prefix):
    _importorskip_unless_ci("rclpy")
    executable = installed_prefix / "lib" / "safefilter" / "safety_filter"
    purelib = sysconfig.get_path("purelib", vars={"base": str(installed_prefix), "platbase": str(installed_prefix)})
    env = dict(os.environ)
    env.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(DOMAIN),
        PYTHONPATH=purelib,  # the installed copy, not the source tree
        PYTHONUNBUFFERED="1",
    )
    config = installed_prefix / "share" / "safefilter" / "config" / "limo.yaml"
    # ros2 run executes the file; its shebang would pick the system python, so run it with ours
    process = subprocess.Popen([sys.executable, str(executable), "--ros-args", "--params-file", str(config)],
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               cwd=str(installed_prefix))
    try:
        output = ""
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and "safety_filter up" not in output:
            line = process.stdout.readline()
            if not line:
                break
            output += line
        assert "safety_filter up" in output, output[-2000:]
        assert "mode=paper" in output
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5)
    # and the copy it ran is the installed one, not this source tree
    where = subprocess.run([sys.executable, "-c", "import safefilter; print(safefilter.__file__)"], env=env,
                           capture_output=True, text=True, check=True, cwd=str(installed_prefix)).stdout
    assert Path(where.strip()).is_relative_to(installed_prefix)
