"""How every node process runs: ``main()`` is ``run(NodeClass)``.

:func:`run` configures the DDS transport, initialises rclpy, spins the node in the
executor :func:`make_executor` chooses until SIGINT/SIGTERM, and cleans up; a bad
parameter ends the process with exit code 2 and one line, not a traceback. A managed node
(:mod:`airbrake_ros.ros.managed`) configures and activates itself before the spin unless
its ``lifecycle_autostart`` is false. :func:`run_composed` does the same for several
nodes in one process and one executor (``bench_container``, ``airbrake bench --compose``).

SIGINT and SIGTERM only set a flag that the spin loop reads between its waits: neither
rclpy's handler (which chains to Python's KeyboardInterrupt) nor Python's own may raise
in the middle of whatever the executor is doing. A KeyboardInterrupt raised inside
rclpy's ``Future.__init__`` left a half-built task whose ``__del__`` printed a traceback
at every such shutdown (seen on a loaded machine in test_valve_safety).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from airbrake_ros.core.parameters import ParameterError
from airbrake_ros.ros import dds_transport
from airbrake_ros.system import realtime


def make_executor(node: Node | None = None):
    """The executor of a node process: rclpy's EventsExecutor, lockstep or realtime;
    ``AIRBRAKE_EXECUTOR=single`` chooses the SingleThreadedExecutor for every node
    (``events``: the EventsExecutor).

    The SingleThreadedExecutor rebuilds its wait set in Python at every ``spin_once``
    (every subscription, timer, service, client and QoS event handler of the node, about
    20 event handlers alone on a controller): in a lockstep PID period that was 3.9 ms of
    CPU in the controller and 3.2 ms in the plant against 1.5 and 1.7 ms with the
    EventsExecutor, whose queue of ready entities lives in C++ (doc/performance.md).
    Its ``spin()`` in rclpy 7.1 keeps a core busy and ignores SIGINT, so :func:`run`
    drives it with ``spin_once(timeout)``, which blocks in its events queue (0.3 % CPU
    at idle, measured) and returns to look at the stop flag. It does not pass the
    message info to subscription callbacks (none of ours takes it).

    Realtime kept the SingleThreadedExecutor until two faults it exposed were found
    (doc/performance.md, section 7): taking DDS's deadline event deadlocks rmw_fastrtps
    (the watches check their deadline themselves now, ``ros/qos.PeerWatch``), and a
    timer reset makes its timer manager dispatch a due timer of the same clock twice
    (plant_sim's command watch runs on a clock of its own now).
    """
    choice = os.environ.get("AIRBRAKE_EXECUTOR", "") or "events"
    if choice == "single":
        executor = SingleThreadedExecutor()
    else:
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    if node is not None:
        executor.add_node(node)
    return executor


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Create the node, spin until shutdown (SIGINT/SIGTERM), clean up; the exit code.

    A bad parameter ends the process with code 2 and one line that names the parameter and
    the accepted range, not a traceback.
    """
    return run_composed([node_factory], sys.argv if args is None else args)


def run_composed(node_factories: list[Callable[[], Node]],
                 args: list[str] | None = None, names: list[str] | None = None) -> int:
    """:func:`run` of several nodes in one process and one executor (a component
    container: ``bench_container``); ``args`` are the process's global ROS arguments
    (each factory gives its node its own), ``names`` name the nodes in an error. They are
    created in order, and closed and destroyed in the reverse order."""
    dds_transport.configure()   # before rclpy.init (AIRBRAKE_DDS_TRANSPORT, doc/can.md)
    scheduling = realtime.from_environment()    # AIRBRAKE_RT_PRIORITY, before DDS's threads
    if scheduling:
        print(scheduling, file=sys.stderr, flush=True)
    rclpy.init(args=[] if args is None else args,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    nodes: list[Node] = []
    code = 0
    try:
        for factory in node_factories:
            nodes.append(factory())
            start = getattr(nodes[-1], "start_lifecycle", None)   # ros/managed.py
            if callable(start):
                start()
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        _profiled(_spin, executor, stop)
    except ParameterError as exc:
        where = f"{names[len(nodes)]}: " if names and len(nodes) < len(names) else ""
        print(f"error: {where}{exc}", file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if not _shut_down_meanwhile():
            raise
    finally:
        # Ctrl-C in a terminal reaches every process of its group, and ros2 launch then
        # sends SIGINT again: a second one must not break the clean-up (closing a bag)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


class _StopRequest:
    """SIGINT/SIGTERM as a flag (see the module docstring); installed at construction."""

    def __init__(self):
        self.requested = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, _signum, _frame) -> None:
        self.requested = True


#: How long the executor waits for work before it looks at the stop flag: the latency of
#: a Ctrl-C. The EventsExecutor's ``spin_once`` blocks in its queue until an event or
#: this timeout (the SingleThreadedExecutor's ``spin()`` is this same loop), so the
#: timeout costs nothing while messages flow.
_STOP_POLL_S = 0.1


def _spin(executor, stop: _StopRequest) -> None:
    # rclpy 7.1's EventsExecutor.spin() keeps a core busy and never returns on SIGINT;
    # spin_once with a timeout blocks in the events queue and sees the flag as well.
    while not stop.requested and rclpy.ok():
        executor.spin_once(timeout_sec=_STOP_POLL_S)


def _profiled(fn, *args):
    """``fn(*args)``, under cProfile when ``AIRBRAKE_PROFILE_DIR`` names a directory: the
    spin of every node process goes to ``<dir>/<executable>.<pid>.prof`` at its end
    (``airbrake bench`` passes the environment on; doc/performance.md)."""
    directory = os.environ.get("AIRBRAKE_PROFILE_DIR")
    if not directory:
        return fn(*args)
    import cProfile
    prof = cProfile.Profile()
    try:
        return prof.runcall(fn, *args)
    finally:
        name = os.path.basename(sys.argv[0])
        prof.dump_stats(os.path.join(directory, f"{name}.{os.getpid()}.prof"))


def _shut_down_meanwhile() -> bool:
    """Whether the context shut down under a failing callback.

    SIGINT shuts the context down under the executor; a message being taken at that
    instant fails to convert (rclpy 7.1), sometimes before the context reports the
    shutdown. After a shutdown that is not an error: give it a moment to show.
    """
    deadline = time.monotonic() + 1.0
    while rclpy.ok() and time.monotonic() < deadline:
        time.sleep(0.01)
    return not rclpy.ok()
