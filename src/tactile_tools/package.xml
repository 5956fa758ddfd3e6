<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tactile_tools</name>
  <version>0.1.0</version>
  <description>Tools for people working with the tactile graph: the Foxglove live view (WebSocket server and MCAP file) of the camera, the marker field, predictions, decisions, a 3D scene and node health; collect, which taps a training set on the rig through the bridge.</description>
  <maintainer email="tactile@example.org">Tactile perception team</maintainer>
  <license>Apache-2.0</license>

  <depend>tactile_common</depend>
  <depend>tactile_msgs</depend>
  <!-- the mixture maths (mdn_perception.mixture, numpy only) draws the densities -->
  <exec_depend>mdn_perception</exec_depend>
  <!-- view_recording reads the recorder's MCAP with tactip_driver.mcap_io; collect labels rows
       with mcap_to_dataset's rule -->
  <exec_depend>tactip_driver</exec_depend>
  <!-- collect checks poses with the decision core's TargetLimits and retry rule -->
  <exec_depend>python3-h5py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- view_probe's Foxglove protocol client: the WebSocket and the advertised protobuf schemas -->
  <exec_depend>python3-websockets</exec_depend>
  <exec_depend>python3-protobuf</exec_depend>
  <!-- foxglove-sdk (PyPI, pinned in tactile_ws/requirements.txt) has no rosdep key -->

  <test_depend>python3-mcap</test_depend>
  <!-- collect's test and benchmark compare with the simulator's fast path and generate_dataset -->
  <test_depend>sim_tactip</test_depend>
  <test_depend>abb_rapid_bridge</test_depend>
  <test_depend>marker_tracker</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
