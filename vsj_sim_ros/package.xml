<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vsj_sim_ros</name>
  <version>0.1.0</version>
  <description>Simulator of the CompAct-VSA variable stiffness joint (eqs 6-12, Table I of Psomopoulou et al.), real time or in lockstep with a controller; publishes sensor_msgs/JointState.</description>
  <maintainer email="vsj-ppc@example.org">VSJ PPC maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>vsj_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-scipy</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
