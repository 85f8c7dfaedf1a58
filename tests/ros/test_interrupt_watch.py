"""InterruptWatch (safefilter.ros.runtime): a SIGINT whose Python handler has not run yet when the
entry point meets the RuntimeError it caused still counts as the interrupt (the DDS cases:
tests/ros/dds/test_ros_interrupt.py)."""

import os
import signal

import pytest

from safefilter.ros.runtime import InterruptWatch


@pytest.fixture(autouse=True)
def python_s_default_sigint():
    """Python's own SIGINT handler, as in a process started from a terminal, and it back afterwards."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_a_quiet_watch_records_a_pending_sigint_without_raising():
    watch = InterruptWatch()
    try:
        assert not watch.settle()  # nothing arrived
        watch.quiet = True
        os.kill(os.getpid(), signal.SIGINT)  # its handler runs at the next check, quietly
        assert watch.settle()
    finally:
        watch.restore()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_without_quiet_the_watch_raises_keyboard_interrupt_as_python_s_default():
    watch = InterruptWatch()
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the handler runs between bytecodes
                pass
        assert watch.interrupted
    finally:
        watch.restore()
