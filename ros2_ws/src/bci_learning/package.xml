<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bci_learning</name>
  <version>0.1.0</version>
  <description>Arbiter (active query gating), actor, learners, evaluator and the MCAP recorder.</description>
  <maintainer email="bci@example.org">Active Brain-Guided RL team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>bci_msgs</exec_depend>
  <exec_depend>bci_sim</exec_depend>
  <exec_depend>bci_eeg</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <!-- from pip (requirements.txt), as rosdep has no key for them: mcap, mcap-ros2-support, foxglove-sdk -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
