"""Start bench nodes as separate OS processes and stop every one of them, always.

There is no ``ros2 launch`` here (and a bench user may not want it): each node is started
with exactly the command line a user would type to run it alone,
``<executable> --ros-args --params-file F ... -p name:=value``, in its own process group,
with a parent-death signal so that no process outlives the launcher even when the launcher
itself is killed. :meth:`ProcessGroup.stop` sends SIGINT (a clean rclpy shutdown that closes
bags), then SIGTERM, then SIGKILL, each after a grace period.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

_PR_SET_PDEATHSIG = 1


try:  # loaded here, not in the child: dlopen between fork and exec can dead-lock
    _prctl = ctypes.CDLL("libc.so.6", use_errno=True).prctl
except OSError:  # pragma: no cover - not glibc
    _prctl = None


def _die_with_parent() -> None:  # runs in the child between fork and exec
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))


def find_executable(name: str) -> str:
    """The console script ``name`` next to this interpreter, else on PATH."""
    local = Path(sys.executable).parent / name
    if local.exists():
        return str(local)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"executable '{name}' not found next to {sys.executable} "
                                "nor on PATH: is airbrake_ros installed (make env)?")
    return found


@dataclass
class NodeProcess:
    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen | None = None
    _log: object = field(default=None, repr=False)

    @property
    def command_line(self) -> str:
        return " ".join(self.argv)


class ProcessGroup:
    """A set of node processes sharing one environment (domain id, discovery range)."""

    def __init__(self, log_dir: Path, env: dict[str, str]):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = env
        self.nodes: list[NodeProcess] = []

    def start(self, name: str, executable: str, ros_args: list[str], *,
              prefix: list[str] | None = None, env: dict[str, str] | None = None
              ) -> NodeProcess:
        """Start a node; ``prefix`` (a command that execs the rest, e.g. ``nsenter
        --net=...`` to run it in another network namespace) and ``env`` (instead of the
        group's) for a node that runs elsewhere."""
        argv = [*(prefix or ()), find_executable(executable), "--ros-args", *ros_args]
        return self._start(name, argv, env)

    def start_module(self, name: str, module: str, args: list[str], *,
                     env: dict[str, str] | None = None) -> NodeProcess:
        """Start ``python -m module args`` with this interpreter (a program that is
        not a console script, such as the node container)."""
        return self._start(name, [sys.executable, "-m", module, *args], env)

    def _start(self, name: str, argv: list[str], env: dict[str, str] | None
               ) -> NodeProcess:
        node = NodeProcess(name=name, argv=argv, log_path=self.log_dir / f"{name}.log")
        node._log = open(node.log_path, "ab")
        node.process = subprocess.Popen(
            argv, stdout=node._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env=env or self.env, process_group=0, preexec_fn=_die_with_parent)
        self.nodes.append(node)
        return node

    def failed(self) -> list[NodeProcess]:
        """Nodes that have exited although nobody asked them to."""
        return [n for n in self.nodes if n.process is not None
                and n.process.poll() is not None]

    def stop(self, names: list[str] | None = None, grace_s: float = 5.0) -> dict[str, int]:
        """Stop the named nodes (all by default); returns their exit codes."""
        targets = [n for n in self.nodes if names is None or n.name in names]
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [n for n in targets if n.process.poll() is None]
            if not alive:
                break
            for n in alive:
                try:
                    os.killpg(n.process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace_s
            while time.monotonic() < deadline and any(
                    n.process.poll() is None for n in alive):
                time.sleep(0.02)
        codes = {}
        for n in targets:
            codes[n.name] = n.process.wait()
            if n._log is not None:
                n._log.close()
                n._log = None
        return codes

    def cpu_s(self) -> dict[str, float]:
        """CPU seconds (user + system) each running node's process has used so far, from
        ``/proc`` (empty where there is none): the difference of two readings is what a
        stretch of the experiment cost each process."""
        ticks = os.sysconf("SC_CLK_TCK")
        out = {}
        for n in self.nodes:
            if n.process is None or n.process.poll() is not None:
                continue
            try:
                fields = Path(f"/proc/{n.process.pid}/stat").read_text().rsplit(")", 1)[1]
            except OSError:
                continue
            utime, stime = fields.split()[11:13]
            out[n.name] = (int(utime) + int(stime)) / ticks
        return out

    def write_manifest(self, path: Path, exit_codes: dict[str, int]) -> None:
        """Which process ran what, with its pid and exit code (for the bench record)."""
        import json
        path.write_text(json.dumps([
            {"name": n.name, "pid": n.process.pid, "argv": n.argv,
             "exit_code": exit_codes.get(n.name), "log": str(n.log_path)}
            for n in self.nodes if n.process is not None], indent=2) + "\n")

    def tail(self, node: NodeProcess, lines: int = 20) -> str:
        try:
            text = node.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])
