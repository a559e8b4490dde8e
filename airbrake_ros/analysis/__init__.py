"""ROS-free analysis of experiments: records read from bags, step metrics tables, the
PID/MPC comparison and robustness runs on the offline twin, what the CAN path's latency
does to the loop, replay comparison and the identification report and plots.

May import ``bag``, ``system``, ``core`` and ``interface``; never rclpy or a runner.
"""
