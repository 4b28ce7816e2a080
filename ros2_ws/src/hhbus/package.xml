<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hhbus</name>
  <version>0.1.0</version>
  <description>The hhbus bench as a Python library (import hhbus): simulate, load_run, compare and the run plots, for scripts and notebooks; ROS-free.</description>
  <maintainer email="hhbus-dev@hhbus.org">hhbus developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hhbus_analysis</exec_depend>
  <exec_depend>hhbus_bringup</exec_depend>
  <exec_depend>hhbus_common</exec_depend>
  <exec_depend>hhbus_driver</exec_depend>
  <exec_depend>hhbus_hst_ctrl</exec_depend>
  <exec_depend>hhbus_plant</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pandas</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
    <hhbus_pip_depend>pyarrow</hhbus_pip_depend>
  </export>
</package>
