<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kew_estimator</name>
  <version>0.1.0</version>
  <description>Adaptive extended Kalman filter estimating the c.g. offsets and divert-thruster
    misalignments of a hovering kinetic-energy-weapon test vehicle from IRU and valve
    telemetry: live ROS 2 node, post-flight bag reduction and live monitor.</description>
  <maintainer email="dev@kew-estimator.invalid">kew_estimator developers</maintainer>
  <license>Apache-2.0</license>

  <!-- what kew_estimator/ and msg_adapters/ import (the message packages also through
       msg_adapters.import_types and play's message lookup) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-jinja2</exec_depend>
  <!-- kew-estimator campaign / monte-carlo (imported only by them) -->
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <!-- with pip (requirements.txt), not from rosdep keys: rosbags, mcap, zstandard, lz4,
       numba, orjson, isal -->

  <!-- the install as `ros2 run` finds it (test_colcon_layout.py) -->
  <test_depend>ament_index_python</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- with pip (requirements-test.txt): ruff, mypy, filterpy, colcon-common-extensions -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
