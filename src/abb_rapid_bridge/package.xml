<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>abb_rapid_bridge</name>
  <version>0.1.0</version>
  <description>ABB IRB 120 over the TacTip labs' RAPID socket protocol: the wire codec and client, a RAPID server module, a simulated controller, and the bridge node with a safe Tap action.</description>
  <maintainer email="tactile@example.org">Tactile perception team</maintainer>
  <license>Apache-2.0</license>

  <depend>tactile_common</depend>
  <depend>tactile_msgs</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
