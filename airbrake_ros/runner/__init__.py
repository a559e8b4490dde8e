"""Running things on the bench: ``processes`` (node processes started with the command
line a user would type, and always stopped), ``session`` (one experiment: recorder and
nodes started, matched, started, run, stopped), ``experiment`` (the one experiment runner
behind ``airbrake bench``, ``airbrake compare`` and the CAN tests, the valve side chosen
in ``valve_side``: simulator or CAN), ``identification`` (the identification experiments)
and ``replay`` (recorded inputs into fresh nodes, outputs compared with the record).

Orchestration only: may import ``analysis``, ``ros`` (for the session's and the replay's
own nodes, imported when they run) and everything below; never rclpy directly.
"""
