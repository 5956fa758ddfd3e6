<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mdn_perception</name>
  <version>0.1.0</version>
  <description>Mixture density network, neural-network and sparse-GP models of tactile perception, their training and Bayesian optimisation, the paper's aliasing experiment and the predictor node.</description>
  <maintainer email="tactile@example.org">Tactile perception team</maintainer>
  <license>Apache-2.0</license>

  <depend>tactile_common</depend>
  <depend>tactile_msgs</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-optuna-pip</exec_depend>
  <exec_depend>python3-gpytorch-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
