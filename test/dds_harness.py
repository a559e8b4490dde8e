"""What the integration tests that talk to nodes over DDS share: the node processes they
start and stop, and a node of the test's own in a private rclpy context.

``test/`` is on ``sys.path`` (pytest's rootdir conftest, no ``__init__.py``), so a test
anywhere below it imports this as ``dds_harness``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

#: The venv's executables: the node entry points (``plant_sim``, ...) and ``airbrake``.
BIN = Path(sys.executable).parent


def start_process(argv: list[str], log: Path | None = None) -> subprocess.Popen:
    """A process in a group of its own, so that a signal reaches it and nothing else; its
    output appended to ``log``, or into a pipe."""
    if log is None:
        return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, process_group=0)
    with open(log, "ab") as stream:
        return subprocess.Popen(argv, stdout=stream, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, process_group=0)


def start_node(executable: str, *ros_args: str, log: Path | None = None) -> subprocess.Popen:
    """``executable --ros-args ros_args`` of the venv (:func:`start_process`)."""
    return start_process([str(BIN / executable), "--ros-args", *ros_args], log)


def stop_processes(processes, timeout_s: float = 10.0) -> None:
    """SIGINT to every process still running (SIGCONT first: a test may have frozen it),
    SIGKILL to any that has not ended after ``timeout_s``."""
    for proc in processes:
        if proc.poll() is not None:
            continue
        os.killpg(proc.pid, signal.SIGCONT)
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


class TestNode:
    """An rclpy node in a context of its own (so that it never meets rclpy's global
    state), with its executor; spun either here (:meth:`spin_until`, :meth:`spin_for`) or
    in a thread of its own (:meth:`spin_in_background`, then :meth:`wait`, with the
    callbacks appending under :attr:`lock`).

    ``processes``: the node processes of the test; a wait fails at once when one of them
    has ended.
    """

    __test__ = False   # not a pytest test class

    def __init__(self, name: str, processes=()):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.processes = list(processes)
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def _check_processes(self) -> None:
        for proc in self.processes:
            if proc.poll() is not None:
                output = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
                raise AssertionError(f"{proc.args[0]} ended with code {proc.returncode}"
                                     + (f":\n{output[-3000:]}" if output else ""))

    # --- spun here
    def spin_until(self, cond, timeout_s: float = 20.0) -> None:
        """Spin until ``cond()``; fails after ``timeout_s`` or when a process ended."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            assert time.monotonic() < deadline, "timed out"
            self._check_processes()
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    # --- spun in a thread
    def spin_in_background(self) -> None:
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:  # noqa: BLE001 - the context shut down under the wait
                return

    def wait(self, cond, timeout_s: float = 10.0) -> None:
        """Until ``cond()`` (evaluated under :attr:`lock`) while the thread spins."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self.lock:
                if cond():
                    return
            assert time.monotonic() < deadline, "timed out"
            self._check_processes()
            time.sleep(0.01)

    def call(self, client, request, timeout_s: float = 10.0):
        """A service call's response (spinning here, or in the thread once started)."""
        future = client.call_async(request)
        if self._thread is None:
            self.spin_until(future.done, timeout_s)
        else:
            self.wait(future.done, timeout_s)
        return future.result()

    def close(self) -> None:
        if self._thread is not None:
            # the thread's spin ends with the context; the node goes with it
            self.context.try_shutdown()
            self._thread.join(timeout=2)
            return
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def assert_sample_for_sample(record, offline) -> None:
    """The DDS run's record is the offline twin's, sample for sample: the same sample
    times, chamber pressures to 1e-6 Pa and commands to 1e-12 (the last sample's command
    may come after the stop and be missing from the record)."""
    import numpy as np

    n = min(record.t_s.size, offline.t_s.size)
    assert n >= 300, n
    np.testing.assert_allclose(record.t_s[:n], offline.t_s[:n], atol=1e-9)
    np.testing.assert_allclose(record.pressure_pa[:n], offline.pressure_pa[:n], atol=1e-6)
    m = min(record.u.size, n)
    assert m >= n - 1, (m, n)
    np.testing.assert_allclose(record.u[:m], offline.u[:m], atol=1e-12)
