<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bci_eeg</name>
  <version>0.1.0</version>
  <description>Feedback sources for the graph: the simulated noisy oracle, and the EEG path (simulated amplifier or file replay, MNE preprocessing, EEGNet ErrP decoder).</description>
  <maintainer email="bci@example.org">Active Brain-Guided RL team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>bci_msgs</exec_depend>
  <exec_depend>bci_sim</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <!-- from pip (requirements.txt), as rosdep has no key for them: mne, edfio (BDF files), pyriemann (xDAWN),
       pylsl (live amplifiers over Lab Streaming Layer), pyxdf (LabRecorder files) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
