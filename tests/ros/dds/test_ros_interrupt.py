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

from helpers import PY, domain, ros_env

DOMAIN = domain(67)

SCRIPT = textwrap.dedent("""
    import os, signal, sys, time
    from safefilter.ros import runtime

    def make_node():
        if {interrupt}:
            # what the process started with (printed, for a failure's message)
            print("SIGINT", signal.getsignal(signal.SIGINT), "blocked", signal.pthread_sigmask(signal.SIG_BLOCK, []),
                  file=sys.stderr)
            start = time.monotonic()
            try:
                os.kill(os.getpid(), signal.SIGINT)
                # wait for the Python handler (behind rclpy's, which runs first): on a loaded
                # machine it once had not run within a fixed loop of 100000 bytecodes
                deadline = time.monotonic() + 20.0
                while time.monotonic() < deadline:
                    time.sleep(0.01)
                print("no KeyboardInterrupt within 20 s", file=sys.stderr)
            except KeyboardInterrupt:
                print(f"KeyboardInterrupt after {{time.monotonic() - start:.3f}} s", file=sys.stderr)
        raise RuntimeError("Unable to convert call argument '0' to Python object")

    sys.exit(runtime.run_node(make_node, []))
""")


def _run(interrupt: bool) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-c", SCRIPT.format(interrupt=interrupt)], env=ros_env(DOMAIN),
                          capture_output=True, text=True, timeout=60)


def test_runtime_error_after_sigint_is_a_clean_stop():
    done = _run(interrupt=True)
    assert done.returncode == 0, done.stderr


def test_runtime_error_without_sigint_is_an_error():
    done = _run(interrupt=False)
    assert done.returncode == 1 and "Unable to convert call argument" in done.stderr, done.stderr
