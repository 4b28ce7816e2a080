<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hhbus_analysis</name>
  <version>0.1.0</version>
  <description>ROS-free runs and studies on the hhbus cores: the in-process closed loop, run metrics, strategy comparison, component sizing, the acceleration-axis study, efficiency and map plots.</description>
  <maintainer email="hhbus-dev@hhbus.org">hhbus developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hhbus_common</exec_depend>
  <exec_depend>hhbus_plant</exec_depend>
  <exec_depend>hhbus_fuzzy</exec_depend>
  <exec_depend>hhbus_driver</exec_depend>
  <exec_depend>hhbus_hst_ctrl</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
    <!-- Python dependencies with no rosdep key in ros/rosdistro (rosdep/python.yaml): pip installs
         them, pinned in requirements.txt (tests/test_package_xml.py) -->
    <hhbus_pip_depend>control</hhbus_pip_depend>
    <hhbus_pip_depend>dask</hhbus_pip_depend>
    <hhbus_pip_depend>distributed</hhbus_pip_depend>
    <hhbus_pip_depend>pyarrow</hhbus_pip_depend>
  </export>
</package>
