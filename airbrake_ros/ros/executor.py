"""How every node process runs: ``main()`` is ``run(NodeClass)``.

:func:`run` configures the DDS transport, initialises rclpy, spins the node in the
executor :func:`make_executor` chooses until SIGINT/SIGTERM, and cleans up; a bad
parameter ends the process with exit code 2 and one line, not a traceback. A managed node
(:mod:`airbrake_ros.ros.managed`) configures and activates itself before the spin unless
its ``lifecycle_autostart`` is false.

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


def make_executor(node: Node):
    """A SingleThreadedExecutor; ``AIRBRAKE_EXECUTOR=events`` selects the EventsExecutor.

    The EventsExecutor has lower latency and CPU use (shared notes; bench/
    bench_realtime_loop.py), but in rclpy 7.1.x its ``spin()`` keeps a core at 100 % and
    ignores SIGINT (with or without timers), so :func:`run` drives it with ``spin_once``;
    it is experimental and rejects subscription callbacks that take the message info, so
    it is not the default.
    """
    if os.environ.get("AIRBRAKE_EXECUTOR", "single") == "events":
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Create the node, spin until shutdown (SIGINT/SIGTERM), clean up; the exit code.

    A bad parameter ends the process with code 2 and one line that names the parameter and
    the accepted range, not a traceback.
    """
    dds_transport.configure()   # before rclpy.init (AIRBRAKE_DDS_TRANSPORT, doc/can.md)
    rclpy.init(args=sys.argv if args is None else args,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    node = None
    code = 0
    try:
        node = node_factory()
        start = getattr(node, "start_lifecycle", None)   # a managed node (ros/managed.py)
        if callable(start):
            start()
        _spin(make_executor(node), stop)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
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
        if node is not None:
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
#: a Ctrl-C. ``spin()`` is this same loop with no timeout (it rebuilds its wait set per
#: call too), so the timeout costs nothing while messages flow.
_STOP_POLL_S = 0.1


def _spin(executor, stop: _StopRequest) -> None:
    # rclpy 7.1's EventsExecutor.spin() keeps a core busy and never returns on SIGINT;
    # spin_once with a timeout blocks in the events queue and sees the flag as well.
    while not stop.requested and rclpy.ok():
        executor.spin_once(timeout_sec=_STOP_POLL_S)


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
