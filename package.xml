<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nfs_ros</name>
  <version>0.1.0</version>
  <description>North finding with a fiber-optic gyro on a turntable: drivers, orchestrator, replay.</description>
  <maintainer email="nfs-ros-maintainers@users.noreply.github.com">nfs_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key below exists for Jazzy: test/packaging/jazzy_keys.txt cites where. -->
  <!-- lifecycle nodes are rclpy.lifecycle (part of rclpy; there is no rclpy_lifecycle) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>nfs_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- rosbags (bag recording, on by default, and replay) is on PyPI only: the key installs it
       with pip; the code needs rosbags >= 0.11 (README, "Use it in your robot"). -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- mcap (Foxglove's MCAP library: bag reading and writing) has no key of its own: the pip key
       mcap-ros2-support installs it as its dependency. -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <!-- a free ROS_DOMAIN_ID per process: ./nfs demo and the tests -->
  <exec_depend>domain_coordinator</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
