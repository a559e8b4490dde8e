"""The bench's ROS interface as plain data: topic and service names.

Importable from every layer (the ROS-free analysis reads bags by these names, the nodes
publish on them); imports nothing. Pressures on these topics are absolute pascals
(``sensor_msgs/FluidPressure``); commands are ``airbrake_msgs/ValveCommand``.
"""
