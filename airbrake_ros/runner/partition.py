"""The network partition row of the fault campaign (doc/safety.md, section 9).

Two hosts on one machine: a "controller host" and a "valve host", two Linux network
namespaces joined by a veth pair on a private /30 (10.200.0.1 and 10.200.0.2; nothing
else is routed: each namespace has only its loopback and its end of the pair).
``pid_controller`` and ``reference_generator`` run on the controller host; ``plant_sim``,
``mcap_recorder`` and the campaign's probe on the valve host. DDS discovers and talks over
that link only: every participant has a Fast DDS profile with the UDPv4 transport alone
(no shared memory, which would cross the namespaces through /dev/shm and hide the
partition), its own veth address as the only interface, no multicast, and the two veth
addresses as initial peers. The fault takes the valve host's end of the link down for
2 s (the interface's IFF_UP flag cleared in process, as ``ip link set ... down``),
then up again.

The row runs in a child process inside the valve host's namespace (``nsenter --net``;
``python -m airbrake_ros.runner.faults --partition-child``):
a process loads its Fast DDS profile once, so the probe of a campaign that already ran
other rows could not change it. The controller host's diagnostics, which the valve host
cannot see while the link is down, are recorded there by an observer
(``python -m airbrake_ros.ros.fault_probe --diagnostics-log``). Namespaces and link are
deleted after the row, also on failure, and leftovers of an earlier run before it.
Requires root (CAP_SYS_ADMIN and CAP_NET_ADMIN); where namespaces are not permitted the
row says so, with the error.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from airbrake_ros.ros import dds_transport

CTL_NS, VALVE_NS = "airbrake_ctl", "airbrake_valve"
CTL_IF, VALVE_IF = "ab_ctl0", "ab_valve0"
CTL_ADDR, VALVE_ADDR = "10.200.0.1", "10.200.0.2"
PREFIX_LEN = 30
CTL_NODES = ("pid_controller", "reference_generator")
CHILD_TIMEOUT_S = 150.0

def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], check=check, capture_output=True, text=True,
                          timeout=10)


def permitted() -> str | None:
    """Why network namespaces cannot be made here, or None when they can."""
    for tool in ("ip", "nsenter"):
        if shutil.which(tool) is None:
            return f"network namespaces not usable here: no `{tool}` command"
    probe = f"airbrake_probe{os.getpid()}"
    try:
        ip("netns", "add", probe)
    except (OSError, subprocess.SubprocessError) as exc:
        err = (getattr(exc, "stderr", "") or str(exc)).strip()
        return f"network namespaces not permitted here (`ip netns add`: {err})"
    ip("netns", "del", probe, check=False)
    return None


def cleanup() -> None:
    """Delete the namespaces (their veth ends go with them) and a veth left in the root
    namespace by a set-up that failed half-way."""
    listed = ip("netns", "list", check=False).stdout.split()
    for ns in (CTL_NS, VALVE_NS):
        if ns in listed:
            ip("netns", "del", ns, check=False)
    for link in (CTL_IF, VALVE_IF):
        if ip("link", "show", link, check=False).returncode == 0:
            ip("link", "del", link, check=False)


def create() -> None:
    """The two hosts and their link (after a cleanup of leftovers)."""
    cleanup()
    ip("netns", "add", CTL_NS)
    ip("netns", "add", VALVE_NS)
    ip("link", "add", CTL_IF, "type", "veth", "peer", "name", VALVE_IF)
    for ns, link, addr in ((CTL_NS, CTL_IF, CTL_ADDR), (VALVE_NS, VALVE_IF, VALVE_ADDR)):
        ip("link", "set", link, "netns", ns)
        ip("-n", ns, "addr", "add", f"{addr}/{PREFIX_LEN}", "dev", link)
        ip("-n", ns, "link", "set", "lo", "up")
        ip("-n", ns, "link", "set", link, "up")


def nsenter(ns: str) -> list[str]:
    return [shutil.which("nsenter") or "nsenter", f"--net=/run/netns/{ns}", "--"]


def write_profiles(out: Path) -> dict[str, str]:
    paths = {}
    for host, own in (("ctl", CTL_ADDR), ("valve", VALVE_ADDR)):
        path = out / f"fastdds_{host}_host.xml"
        path.write_text(dds_transport.udp_only_profile(
            "airbrake_veth", own, (CTL_ADDR, VALVE_ADDR),
            "fault campaign: DDS on the veth link only (runner/partition.py)"))
        paths[host] = str(path)
    return paths


def host_env(profile: str) -> dict[str, str]:
    """DDS through the profile alone: rmw_fastrtps changes nothing (SYSTEM_DEFAULT), the
    package's own transport choice stays out (rmw_default)."""
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": profile,
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
            "AIRBRAKE_DDS_TRANSPORT": "rmw_default"}


def run_partition_row(situation: str, out: Path, domain: int,
                      log: Callable[[str], None] = print) -> dict:
    """The partition row's fields (or a note saying why it could not run)."""
    why = permitted()
    if why is not None:
        return {"note": why}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    profiles = write_profiles(out)
    (out / "row.json").unlink(missing_ok=True)
    try:
        create()
        env = dict(os.environ, PYTHONUNBUFFERED="1", **host_env(profiles["valve"]))
        with open(out / "partition_child.log", "wb") as child_log:
            proc = subprocess.run(
                [*nsenter(VALVE_NS), sys.executable, "-m", "airbrake_ros.runner.faults",
                 "--partition-child", "--out", str(out), "--situation", situation,
                 "--domain-id", str(domain), "--ctl-profile", profiles["ctl"]],
                env=env, stdout=child_log, stderr=subprocess.STDOUT, timeout=CHILD_TIMEOUT_S,
                stdin=subprocess.DEVNULL)
        if not (out / "row.json").is_file():
            tail = (out / "partition_child.log").read_text(errors="replace")[-600:]
            return {"note": f"the partition bench failed (exit {proc.returncode}): {tail}"}
        row = json.loads((out / "row.json").read_text())
    except (OSError, subprocess.SubprocessError) as exc:
        err = (getattr(exc, "stderr", "") or "").strip()
        return {"note": f"the partition bench failed: {exc} {err}".strip()}
    finally:
        cleanup()
    log(f"faults: network_partition ({situation}): link {CTL_ADDR}-{VALVE_ADDR} down "
        f"{row.get('link_down_s', '?')} s; namespaces deleted")
    return {k: v for k, v in row.items() if k not in ("fault", "situation", "what")}


def observer(out: Path, env: dict[str, str]) -> subprocess.Popen:
    """The controller host's diagnostics, recorded there (JSON lines)."""
    from airbrake_ros.runner.processes import _die_with_parent
    log = open(out / "ctl_observer.log", "wb")
    proc = subprocess.Popen(
        [*nsenter(CTL_NS), sys.executable, "-m", "airbrake_ros.ros.fault_probe",
         "--diagnostics-log", str(out / "ctl_diagnostics.jsonl")],
        env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        process_group=0, preexec_fn=_die_with_parent)
    log.close()
    return proc


def read_diags(path: Path) -> list:
    try:
        lines = path.read_text().splitlines()
    except OSError:
        return []
    out = []
    for line in lines:
        try:
            t, name, level, message = json.loads(line)
        except ValueError:
            continue   # the line being written
        out.append((t, name, level, message, {}))
    return out


# <linux/sockios.h>: get and set an interface's flags (struct ifreq: name, short flags)
SIOCGIFFLAGS, SIOCSIFFLAGS = 0x8913, 0x8914
IFF_UP = 0x1
_IFREQ = "16sh"


def set_link_up(interface: str, up: bool) -> None:
    """Set ``interface`` (of this process's network namespace) up or down, in process.

    The ioctl takes 0.1-0.5 ms, where ``ip link set`` as a subprocess took 4-8 ms on the
    quiet machine (81 ms at worst) between the campaign's fault stamp and the link going
    down: that start-up was counted as detection time.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        name = interface.encode()
        request = struct.pack(_IFREQ, name, 0)
        flags = struct.unpack(_IFREQ, fcntl.ioctl(sock, SIOCGIFFLAGS, request)[:18])[1]
        flags = flags | IFF_UP if up else flags & ~IFF_UP
        fcntl.ioctl(sock, SIOCSIFFLAGS, struct.pack(_IFREQ, name, flags))


def link_down(seconds: float) -> str:
    """The fault: the valve host's end of the link down, then up again (the caller's
    fault stamp is taken just before: the link is down within a millisecond of it)."""
    t0 = time.monotonic()
    set_link_up(VALVE_IF, False)
    time.sleep(max(0.0, seconds - (time.monotonic() - t0)))
    set_link_up(VALVE_IF, True)
    return f"link down {time.monotonic() - t0:.2f} s, then up"
