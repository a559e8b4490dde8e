"""The ROS 2 layer shared by the nodes, the only place besides ``nodes`` that imports
rclpy: ``qos`` (the bench topics' QoS profiles), ``stamps`` (header stamps as integer
nanoseconds), ``diagnostics`` (``/diagnostics`` statuses), ``params`` (the core's parameter
sets declared as typed, range-checked ROS parameters; on-set validates, post-set applies),
``executor`` (``run()``: a node process's main, executor choice, exit codes),
``managed`` (the lifecycle base of the valve sides and the controllers),
``dds_transport`` (the Fast DDS profile chosen before ``rclpy.init``), ``control_loop``
(the base of every controller node), ``gain_scheduling`` (the gain-scheduled controller's
parameters), ``valve_side`` (what a valve side publishes), ``bag_qos`` (rclpy QoS profiles
for recording and playing bags), and the nodes that the runner uses itself:
``bench_monitor`` (the bench session's watcher) and ``replay_driver`` (a replay's
publisher and collector).

May import ``bag``, ``can``, ``system``, ``core`` and ``interface``; never ``nodes`` or
the layers above.
"""
