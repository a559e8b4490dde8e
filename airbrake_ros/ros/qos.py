"""The QoS profiles of the bench's topics, defined once for every node.

Every sample and command matters (the lockstep bench advances on them), so the bench's
topics are reliable and volatile, with a queue deep enough for a 1 kHz burst while a
subscriber is busy.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Pressures, references, commands, controller status, estimates.
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: ``/diagnostics``: a status per node and period.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
#: ``/brake/emergency_stop``, ``/brake/valve_owner``: the last states, also for a node that
#: starts later (a valve side started after an e-stop was pressed stops at once); a few
#: deep, so that a late reader gets the latest state of every writer in order.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: ``/clock``: every tick of the lockstep simulator is a step of every node.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
