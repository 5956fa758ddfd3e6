<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sequential_decision</name>
  <version>0.1.0</version>
  <description>The closed loop: the sequential-decision node that taps, fuses each episode's predictions and accepts, re-taps or stops; its policies (paper, fused, active), episode-frame fusion, ambiguity map, episode runner and metrics.</description>
  <maintainer email="tactile@example.org">Tactile perception team</maintainer>
  <license>Apache-2.0</license>

  <depend>mdn_perception</depend>
  <depend>tactile_common</depend>
  <depend>tactile_msgs</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
