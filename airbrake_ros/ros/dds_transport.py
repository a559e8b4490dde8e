"""The DDS transport of the package's nodes, chosen before ``rclpy.init``.

With Fast DDS and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (what every bench, test and
CI run here uses), rmw_fastrtps always adds the shared-memory transport. When a
participant first sends to another process's shared-memory port (a new subscriber's
process, a discovery answer), Fast DDS checks that port's listeners and, if they were
checked just before, sleeps a fixed ``healthy_check_timeout / 3`` = 333 ms inside the
send, holding the participant's send locks; rclpy keeps the GIL during ``publish``, so the
whole process stands still that long (measured, doc/can.md section 2). ``udp_loopback``
gives the participant the same loopback-only discovery with UDP alone: no shared-memory
port is ever opened, by it or towards it (UDP on loopback was also faster here: a
two-process round trip median 244 us against 345 us).

But UDP has less room for bursts: a Python subscriber fed thousands of messages a
second loses some over UDP (socket buffer) where shared memory kept up (measured with
bench/bench_can_roundtrip.py: at 4000 status frames/s 1425 of 2000 pressure messages a
second arrived against 1999). So it is a choice, not the default: ``can_bridge`` takes it
(its ``dds_transport`` parameter), and :func:`configure`, called by
:func:`airbrake_ros.ros.executor.run` for every node, takes it when
``AIRBRAKE_DDS_TRANSPORT=udp_loopback`` is set, as the CAN bench does for all its nodes
(``dds_transport`` of ``config/bench_can.yaml``). It leaves things alone for another rmw,
another discovery range, ``ROS_STATIC_PEERS`` or a Fast DDS profile file of the user's.
"""

from __future__ import annotations

import hashlib
import os
import tempfile

CHOICES = ("udp_loopback", "rmw_default")
ENV = "AIRBRAKE_DDS_TRANSPORT"

def udp_only_profile(name: str, own_address: str, peers: tuple[str, ...],
                     purpose: str) -> str:
    """A Fast DDS profile file: the participant talks UDPv4 on ``own_address`` alone (no
    shared memory, no multicast), ``peers`` are its initial peers (32 participants per
    host), and every writer heartbeats every 100 ms.

    The heartbeat: a reliable reader that lost samples (its process stopped, the link
    down) delivers nothing newer until the writer's next heartbeat repairs the gap, every
    100 ms instead of Fast DDS's 3 s (doc/safety.md, section 9).
    """
    peer_locators = "\n".join(
        f"            <locator><udpv4><address>{peer}</address></udpv4></locator>"
        for peer in peers)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- airbrake_ros: {purpose} -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>{name}</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>{own_address}</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="{name}" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports><transport_id>{name}</transport_id></userTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>{own_address}</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
{peer_locators}
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>{own_address}</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
    <data_writer profile_name="{name}_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
"""


# What rmw_fastrtps makes of ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (no multicast,
# 127.0.0.1 as the initial peer), minus the shared-memory transport.
UDP_LOOPBACK_PROFILE = udp_only_profile(
    "airbrake_udp_loopback", "127.0.0.1", ("127.0.0.1",),
    "UDP on the loopback interface only, no shared memory (doc/can.md)")
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
UDP_NOTE = "DDS transport: UDP on 127.0.0.1 only, no shared memory"
last_note = ""   # what the last configure() did, one line (nodes may log it)


def _write_profile() -> str:
    digest = hashlib.sha256(UDP_LOOPBACK_PROFILE.encode()).hexdigest()[:12]
    path = os.path.join(tempfile.gettempdir(),
                        f"airbrake_ros-fastdds-udp-loopback-{digest}.xml")
    if not os.path.isfile(path):
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(UDP_LOOPBACK_PROFILE)
        os.replace(tmp, path)
    return path


def configure(requested: str | None = None, environ=os.environ) -> str:
    """Set up this process's environment for its DDS participant; what was done.

    ``requested``: ``udp_loopback`` or ``rmw_default``; None: ``AIRBRAKE_DDS_TRANSPORT``,
    else ``rmw_default``. Call before ``rclpy.init`` (the participant is made there);
    a process already configured (the profile variable set) is left as it is.
    """
    global last_note
    last_note = _configure(requested or environ.get(ENV, "") or "rmw_default", environ)
    return last_note


def _configure(requested: str, environ) -> str:
    if requested != "udp_loopback":
        return f"DDS transport: rmw default ({requested})"
    rmw = environ.get("RMW_IMPLEMENTATION", "") or "rmw_fastrtps_cpp"
    if not rmw.startswith("rmw_fastrtps"):
        return f"DDS transport: {rmw}'s default"
    localhost_only = environ.get("ROS_LOCALHOST_ONLY", "") == "1"
    if environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "") != "LOCALHOST" and \
            not localhost_only:
        if environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "") == _profile_path_if_any():
            return UDP_NOTE
        return ("DDS transport: rmw default (discovery range not LOCALHOST; shared "
                "memory may stall publishes 333 ms, see doc/can.md)")
    if environ.get("ROS_STATIC_PEERS", "").strip():
        return "DDS transport: rmw default (ROS_STATIC_PEERS set)"
    if any(environ.get(v) for v in _PROFILE_VARS):
        return "DDS transport: the Fast DDS profile file of the environment"
    try:
        path = _write_profile()
    except OSError as exc:
        return f"DDS transport: rmw default (cannot write the profile: {exc})"
    environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
    # the profile keeps discovery on loopback; LOCALHOST would make rmw_fastrtps add its
    # own shared-memory and UDP transports to it
    environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    environ.pop("ROS_LOCALHOST_ONLY", None)
    return UDP_NOTE


def _profile_path_if_any() -> str | None:
    digest = hashlib.sha256(UDP_LOOPBACK_PROFILE.encode()).hexdigest()[:12]
    return os.path.join(tempfile.gettempdir(),
                        f"airbrake_ros-fastdds-udp-loopback-{digest}.xml")
