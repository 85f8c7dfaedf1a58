"""What the ROS executables (the two filter nodes and the two emulators) share: the arm topic's
QoS, the executor and its spin loop, and a start-up/shutdown that exits 0 on a clean Ctrl-C."""

from __future__ import annotations

import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["ARM_QOS", "ARM_QOS_VOLATILE", "InterruptWatch", "make_executor", "run_node", "shutdown_rclpy", "spin"]

#: A latched arm: what ``limo-sim`` publishes, and the node's subscription with ``arm_transient_local``.
ARM_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The node's arm subscription by default: reliable + volatile matches volatile publishers (ROS 2's
#: default QoS, the paper's stack) and transient-local ones; a transient-local subscription would
#: not match a volatile publisher at all ("offering incompatible QoS").
ARM_QOS_VOLATILE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def make_executor(kind: str):
    """``"single_threaded"``: ``SingleThreadedExecutor``; ``"events"``: ``rclpy.experimental.EventsExecutor``."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return SingleThreadedExecutor()


def spin(executor, kind: str):
    """Spin until shutdown. ``EventsExecutor.spin()`` delivers no callback with the Jazzy PyPI wheels
    used here (rclpy 7.1.x: it busy-loops at 100% CPU holding the GIL, see bench/README.md) while its
    ``spin_once`` works, so the events executor is driven by ``spin_once``."""
    if kind == "events":
        ctx = executor.context
        while ctx.ok():
            executor.spin_once(timeout_sec=0.1)
    else:
        executor.spin()


class InterruptWatch:
    """Whether Ctrl-C (SIGINT) arrived while spinning.

    A SIGINT that lands while rclpy converts a taken message to Python (``take_message``)
    surfaces as pybind11's ``RuntimeError: Unable to convert call argument '0' to Python
    object`` instead of ``KeyboardInterrupt`` (seen once in CI: the node exited 1 on a clean
    stop). The entry points treat a ``RuntimeError`` after a SIGINT as the interrupt it is.
    Installed before ``rclpy.init``, so rclpy's own handler (which wakes the executor) still
    runs first and chains to this one, which records and raises ``KeyboardInterrupt`` as
    Python's default does. Off the main thread (no handler can be set there), or when SIGINT is
    ignored, it records nothing.

    rclpy's handler also shuts the contexts down, from a thread of its own, after passing the
    signal on. The main thread can then meet the shut-down context (``RCLError``, a
    ``RuntimeError``) before it has run the Python handler, which runs only between bytecodes
    (seen in CI: limo-sim exited 1 on a clean stop). :meth:`settle` runs a pending handler first:
    set ``quiet`` (a plain attribute store, which runs no Python code), then call it; the
    handler records the interrupt and does not raise."""

    def __init__(self):
        self.interrupted = False
        self.quiet = False
        self._previous = None
        # only over a Python handler (Python's default raises KeyboardInterrupt); an ignored
        # SIGINT (a process started in the background) stays ignored
        if threading.current_thread() is threading.main_thread() and callable(signal.getsignal(signal.SIGINT)):
            self._previous = signal.getsignal(signal.SIGINT)
            signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum, frame):
        self.interrupted = True
        if self.quiet:
            return
        self._previous(signum, frame)
        raise KeyboardInterrupt  # if the previous handler returned

    def settle(self) -> bool:
        """Whether SIGINT arrived, a pending one's handler run first (CPython runs pending signal
        handlers at the start of a Python call: this one, before its body, so ``quiet`` must be
        set by the caller)."""
        return self.interrupted

    def restore(self):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def stopped_from_outside(watch: InterruptWatch) -> bool:
    """Called on a ``RuntimeError`` out of the spin: whether it is a stop from outside, not a bug.
    Either SIGINT reached Python's handler (:class:`InterruptWatch`, a pending one run first), or
    rclpy's own handler, which also answers SIGINT and SIGTERM where Python ignores SIGINT (a
    process started in the background), has shut the default context down, so that the spin met a
    context no longer valid (``RCLError``). Set ``watch.quiet`` before calling it: CPython runs a
    pending handler at the start of a Python call, this one's too."""
    return watch.settle() or not rclpy.ok()


def shutdown_rclpy():
    """Shut the default context down unless it already is. rclpy's own SIGINT handling shuts it
    down from a thread of its own, so it can happen between ``rclpy.ok()`` and
    ``rclpy.shutdown()`` (``RCLError: rcl_shutdown already called``, seen in a test of
    :class:`InterruptWatch`): that one error means the work is done."""
    try:
        rclpy.try_shutdown()
    except _rclpy.RCLError as exc:
        if "already called" not in str(exc):
            raise


def run_node(make_node, args, executor_kind=None, on_ready=None, program="safety_filter", drive=None) -> int:
    """Init rclpy with ``args``, build ``make_node()``, spin it on ``executor_kind``
    (default: the node's ``config.executor``) until Ctrl-C, and clean up
    (``node.close()`` if it has one). A ``ValueError`` from the node's
    parameters ends it with exit code 2 and the message, after ``program``.
    ``drive(node, executor)``, if given, runs instead of the spin (an emulator
    that steps itself) and its return value is the exit code."""
    watch = InterruptWatch()
    rclpy.init(args=[program, *args])
    node = None
    rc = 0
    try:
        node = make_node()
        kind = executor_kind or node.config.executor
        executor = make_executor(kind)
        executor.add_node(node)
        if on_ready is not None:
            on_ready()
        if drive is None:
            spin(executor, kind)
        else:
            rc = drive(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f"{program}: bad parameter: {exc}", file=sys.stderr)
        rc = 2
    except RuntimeError:
        watch.quiet = True  # before any Python call: a pending SIGINT's handler then records, not raises
        if not stopped_from_outside(watch):
            raise
    finally:
        watch.restore()
        if node is not None:
            if hasattr(node, "close"):
                node.close()
            node.destroy_node()
        shutdown_rclpy()
    return rc
