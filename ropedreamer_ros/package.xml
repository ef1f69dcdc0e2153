<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ropedreamer_ros</name>
  <version>0.1.0</version>
  <description>ROS 2 nodes for RopeDreamer: rope simulator, learned-dynamics forecaster and MCAP recorder.</description>
  <maintainer email="ropedreamer@example.org">RopeDreamer developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ropedreamer_core (the ROS-free library: pip install -e . at the repository root) is a
       Python dependency with no rosdep key; see the repository README. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
