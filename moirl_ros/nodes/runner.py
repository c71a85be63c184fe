"""The shared main() body of the nodes: parse --help, spin until Ctrl-C, always clean up."""

from __future__ import annotations

import argparse
from collections.abc import Callable
import difflib
import faulthandler
import signal
import sys
import threading

from moirl_ros.core.errors import MoirlError
from moirl_ros.msg_utils import rcl_error_line
import rclpy
from rclpy._rclpy_pybind11 import RCLInvalidROSArgsError
from rclpy.exceptions import (InvalidServiceNameException, InvalidTopicNameException,
                              ParameterException)
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

#: How long (s) destroying the node and shutting rclpy down may take before the process is
#: ended anyway. Fast DDS can deadlock when a participant is destroyed while its discovery
#: callbacks run (seen once: an mpc_node refusing its parameters 0.1 s after it started, in
#: a domain with other nodes, hung for minutes in DomainParticipant::set_listener with its
#: discovery thread waiting on a lock; eProsima/Fast-DDS#6513 is the busy wait).
TEARDOWN_TIMEOUT_S = 10.0


def run_node(node_class: type[Node], parser: argparse.ArgumentParser,
             argv: list[str] | None = None, *,
             make_spin_executor: Callable[[], Executor] | None = None,
             teardown_timeout_s: float = TEARDOWN_TIMEOUT_S) -> int:
    """Run a node until Ctrl-C or an external shutdown.

    The node is destroyed before rclpy shuts down, also when its ``__init__`` fails (on
    parameters it refuses; then by rclpy's ``Node.destroy_node`` only): left to the garbage
    collector, its DDS participant would be torn down at interpreter exit, after the
    context. A signal during the construction stops the node once it is built (a second
    one at once). Once spinning ends, a further Ctrl-C is ignored and SIGTERM has its default
    effect again, and a teardown that takes longer than ``teardown_timeout_s`` ends the
    process (status 1, every thread's traceback on stderr).

    Args:
        node_class: the node (constructed without arguments, after rclpy.init).
        parser: the node's --help parser; it sees the arguments that are not ROS's.
        argv: the command line, default sys.argv.
        make_spin_executor: builds the executor that spins the node (e.g. make_executor);
            default a SingleThreadedExecutor.
        teardown_timeout_s: the longest the teardown may take (s).

    Returns:
        0, or 2 when the node rejected its parameters (the message names them).
    """
    argv = sys.argv if argv is None else argv
    # From here a signal only sets this: one during rclpy.init or the node's construction
    # stops the node as it starts spinning, and the whole node is destroyed.
    stop = stop_on_signals()
    try:
        parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
        # Our own SIGINT/SIGTERM handling (stop_on_signals), not rclpy's.
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except RCLInvalidROSArgsError as exc:     # e.g. --params-file of a missing file
        print(f'{parser.prog}: invalid ROS arguments: {rcl_error_line(exc)}', file=sys.stderr)
        return 2
    # Made in two steps so that a node whose __init__ raises can still be destroyed.
    node = node_class.__new__(node_class)
    built = False
    status = 0
    try:
        node.__init__()
        built = True
        warn_unknown_parameters(node)
        spin_until_signalled(
            node, stop, executor=None if make_spin_executor is None else make_spin_executor())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (MoirlError, ParameterException, InvalidTopicNameException,
            InvalidServiceNameException) as exc:
        message = str(exc).removeprefix(f'{parser.prog}: ')
        print(f'{parser.prog}: invalid parameters: {message}', file=sys.stderr)
        status = 2
    finally:
        # A second SIGINT is usual (ros2 launch sends one after the terminal's) and must not
        # cut the teardown short (irl_node lets its iteration in flight finish); a SIGTERM
        # (launch's next step) ends it.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        # A C-level watchdog: a deadlocked teardown may hold the GIL.
        try:
            faulthandler.dump_traceback_later(teardown_timeout_s, exit=True,
                                              file=sys.__stderr__)
        except (AttributeError, RuntimeError, ValueError):   # no stderr to write to
            pass
        try:
            if built:
                node.destroy_node()
            else:
                destroy_half_built(node)
            rclpy.try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()
    return status


def destroy_half_built(node: Node) -> None:
    """Free what rclpy made for a node whose ``__init__`` raised.

    rclpy's own teardown only, since the node's override may need what its ``__init__`` did
    not make.

    If rclpy's ``Node.__init__`` itself failed part way (``use_sim_time:=5`` fails in its
    TimeSource, before the attributes ``Node.destroy_node`` needs), the rcl node is freed
    directly; before its creation (an invalid node name) there is nothing.
    """
    try:
        Node.destroy_node(node)
    except AttributeError:
        handle = getattr(node, '_Node__node', None)   # rclpy's rcl node, name-mangled
        if handle is not None:
            handle.destroy_when_not_in_use()


def unknown_parameters(node: Node) -> list[str]:
    """Names given to the node (``-p``, ``--params-file``) that it never declared."""
    # rclpy keeps the overrides only privately; without them there is nothing to compare.
    given = getattr(node, '_parameter_overrides', {})
    return sorted(name for name in given if not node.has_parameter(name))


def warn_unknown_parameters(node: Node) -> None:
    """Log each parameter given to the node that it does not have.

    rclpy ignores such a value without a word, so a typo would otherwise look like a setting
    that took.
    """
    known = node.list_parameters([], 0).names
    for name in unknown_parameters(node):
        close = difflib.get_close_matches(name, known, n=1)
        hint = f' (did you mean {close[0]}?)' if close else ''
        node.get_logger().warning(
            f'parameter {name} is not a parameter of {node.get_name()}: ignored{hint}')


def stop_on_signals() -> threading.Event:
    """Make SIGINT and SIGTERM set the returned event from now on.

    See spin_until_signalled for why; a second one raises KeyboardInterrupt, so a node stuck
    before it spins (a slow construction) still ends on Ctrl-C.
    """
    stop = threading.Event()

    def handler(*_) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return stop


def spin_until_signalled(node: Node, stop: threading.Event, *,
                         executor: Executor | None = None) -> None:
    """Spin ``node`` until ``stop`` is set (by SIGINT or SIGTERM: stop_on_signals).

    rclpy's own handlers raise KeyboardInterrupt wherever Python happens to be; inside a
    message conversion of rclpy that surfaces as a RuntimeError, and Ctrl-C then exits 1
    (seen on a loaded machine). With the events executor they shut the context down while a
    timer callback runs, which then fails to publish ("Exception in 'timers' callback",
    sim_node, 9 of 38 make demo runs). Here the handler only sets a flag that this loop checks,
    and the context stays valid until the node is destroyed.

    Args:
        node: the node.
        stop: the event of stop_on_signals.
        executor: what spins it; default a SingleThreadedExecutor. Not make_executor() for
            the MPC: with the events executor its 100 Hz timer fell to ~30 Hz behind the
            250 Hz joint-state callbacks and the arm went unstable (measured, make demo).
    """
    if executor is None:
        executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not stop.is_set() and node.context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown(timeout_sec=0)


def make_executor():
    """Return rclpy's C++ events executor when available, else the single-threaded one (sim_node).

    The events executor costs ~0.4 ms less Python per wake-up than SingleThreadedExecutor
    (which rebuilds its wait set every time): with 250 Hz joint states and 100 Hz ticks that
    halves a node's CPU use (bench/bench_sim.py). Spin it with spin_once and a timeout: its
    spin() does not return to Python on a signal.
    """
    try:
        from rclpy.experimental.events_executor import EventsExecutor
        return EventsExecutor()
    except ImportError:
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
