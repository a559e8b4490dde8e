"""Files and the operating system, without ROS: where the shipped parameter files are
(source tree or the package's share directory), atomic text writes, the YAML formats the
project reads and writes (ROS 2 parameter files for tools that are not nodes, the LPV model
file) and real-time scheduling helpers.

May import ``core`` (for the parameter specifications and model types it reads into).
"""
