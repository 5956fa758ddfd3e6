<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sim_tactip</name>
  <version>0.1.0</version>
  <description>A PyBullet TacTip over nine ridged stimuli that reproduces tactile perceptual aliasing: soft-tip marker model, camera renderer, sim camera node and data-set generator.</description>
  <maintainer email="tactile@example.org">Tactile perception team</maintainer>
  <license>Apache-2.0</license>

  <depend>tactile_common</depend>
  <depend>tactile_msgs</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
