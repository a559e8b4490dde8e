"""The ROS-free mathematics of the bench: units, typed parameter sets, the nonlinear valve
and chamber plant, the PWM rule and valve driver, reference profiles, step metrics, the
offline closed loop, and the sub-packages ``models`` (state-space and LPV models),
``control`` (PID, MPC, Kalman filter, gain scheduling), ``ident`` (PRBS, q-Markov Cover,
ARX) and ``can`` (the valve's CAN protocol and link supervision).

Imports nothing outside ``core`` (no rclpy, no message packages, no files found by
configuration lookup): everything here is plain Python and numpy, tested with pytest.
"""
