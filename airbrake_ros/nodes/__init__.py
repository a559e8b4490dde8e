"""One executable per module, each a thin rclpy node over the core: ``plant_sim`` (the
simulated valve and chamber, lockstep or realtime), ``can_bridge`` (the valve behind CAN,
seen from ROS as ``plant_sim``), ``reference_generator``, ``pid_controller``,
``kalman_estimator`` and ``gs_mpc`` (the paper's controllers), ``prbs_exciter`` (the
identification excitation), ``mcap_recorder`` and ``bag_player`` (rosbag2 MCAP bags
recorded and played without rosbag2), ``live_view`` (the bench in Foxglove). Each
``main()`` is a console script of the package.

May import ``ros`` and everything below it; above it, only the CLI runs a node in its
own process (``airbrake bag play`` is ``bag_player.main``).
"""
