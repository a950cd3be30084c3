<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vsj_studies</name>
  <version>0.1.0</version>
  <description>ROS-free studies of the PPC on the CompAct-VSA model: N closed loops at once (the controller's law and the simulator's model, vectorized), the rate study, the gain tuner, the Monte Carlo of plants and noise, and the batch benchmark. Imports the ROS-free modules of the other packages only.</description>
  <maintainer email="vsj-ppc@example.org">VSJ PPC maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>vsj_msgs_py</exec_depend>
  <exec_depend>vsj_sim_ros</exec_depend>
  <exec_depend>vsj_ppc_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-joblib</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
