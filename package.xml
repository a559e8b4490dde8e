<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>airbrake_ros</name>
  <version>0.1.0</version>
  <description>Air-brake test bench on ROS 2: electro-pneumatic valve plant simulator, pressure controllers (PID, gain-scheduled MPC), reference generator, CAN I/O and MCAP recording.</description>
  <maintainer email="airbrake_ros@example.com">airbrake_ros developers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>airbrake_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the MPC's compiled kernels (core/control/pilot_mpc_kernels.py; without it the
       Python loops run) -->
  <exec_depend>python3-numba</exec_depend>

  <!--
    Python packages that are normally installed with pip (requirements.txt pins
    them; tools/setup_env.sh installs them into .venv). The rosdep keys below are
    best judgement and were not checked against a rosdep database from this
    machine: python3-can is a long-standing key; python3-cantools maps to the
    Debian/Ubuntu package of that name; osqp, quadprog, mcap and rosbags follow the
    "<name>-pip" convention of rosdep's python.yaml. If `rosdep resolve` does not
    know one of them on your system, run `rosdep install -r ...` (continue on
    errors) and `pip install -r requirements.txt` for the rest.
  -->
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools</exec_depend>
  <exec_depend>python3-osqp-pip</exec_depend>
  <exec_depend>python3-quadprog-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- bench/bench_controllers.py compares with python-control's MPC -->
  <test_depend>python3-control-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
