"""Ctrl-C while rclpy converts a message: the entry point still exits 0 (safefilter.ros.runtime.InterruptWatch).

A SIGINT that lands inside rclpy's ``take_message`` surfaces as pybind11's ``RuntimeError``
instead of ``KeyboardInterrupt`` (seen once in CI: the node exited 1 on a clean stop). The race
cannot be timed from outside, so each case runs ``run_node`` in its own process (its main
thread, real rclpy on loopback) with a ``make_node`` that plays it: a real SIGINT to itself,
then the ``RuntimeError`` pybind11 raises. Without a SIGINT the ``RuntimeError`` is a bug and
must still end the process with an error.
"""

from __future__ import annotations

import subprocess
import textwrap

import pytest

from helpers import PY, domain, ros_env

DOMAIN = domain(67)

SCRIPT = textwrap.dedent("""
    import os, signal, sys, time
    import rclpy
    from safefilter.ros import runtime

    # as the process was started: from a terminal (Python's handler) or in the background (ignored)
    signal.signal(signal.SIGINT, {disposition})

    def make_node():
        if {interrupt}:
            start = time.monotonic()
            try:
                os.kill(os.getpid(), signal.SIGINT)
                # until Python's handler raises (behind rclpy's, which runs first) or rclpy's has
                # shut the context down (its own thread)
                deadline = time.monotonic() + 20.0
                while time.monotonic() < deadline and rclpy.ok():
                    time.sleep(0.01)
                print(f"context shut down: {{not rclpy.ok()}}", file=sys.stderr)
            except KeyboardInterrupt:
                print(f"KeyboardInterrupt after {{time.monotonic() - start:.3f}} s", file=sys.stderr)
        raise RuntimeError("Unable to convert call argument '0' to Python object")

    sys.exit(runtime.run_node(make_node, []))
""")

DEFAULT, IGNORED = "signal.default_int_handler", "signal.SIG_IGN"


def _run(interrupt: bool, disposition: str = DEFAULT) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-c", SCRIPT.format(interrupt=interrupt, disposition=disposition)],
                          env=ros_env(DOMAIN), capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("disposition", [DEFAULT, IGNORED])
def test_runtime_error_after_sigint_is_a_clean_stop(disposition):
    """With Python's handler the watch records the interrupt; with SIGINT ignored by Python, rclpy's
    handler still shuts the context down, and a RuntimeError then is the stop too."""
    done = _run(interrupt=True, disposition=disposition)
    assert done.returncode == 0, done.stderr


def test_runtime_error_without_sigint_is_an_error():
    done = _run(interrupt=False)
    assert done.returncode == 1 and "Unable to convert call argument" in done.stderr, done.stderr
