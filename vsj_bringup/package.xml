<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vsj_bringup</name>
  <version>0.1.0</version>
  <description>Everything that needs both the plant and the controller under ROS: the in-process closed-loop harness (also a pytest plugin), demos, recording and analysis, fault injection and benchmarks, and the shipped configs (share/vsj_bringup/config). The controller package never imports the plant; this one imports both. The ROS-free studies are vsj_studies.</description>
  <maintainer email="vsj-ppc@example.org">VSJ PPC maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>vsj_msgs_py</exec_depend>
  <exec_depend>vsj_sim_ros</exec_depend>
  <exec_depend>vsj_ppc_ros</exec_depend>
  <exec_depend>vsj_studies</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pytest</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>


  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
