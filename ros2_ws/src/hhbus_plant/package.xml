<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hhbus_plant</name>
  <version>0.1.0</version>
  <description>Vehicle, hydraulic units, e-motor, accumulator and efficiency models of the series HST bus; backward quasi-static solver, forward plant, optimisation maps; the plant node (time master in lockstep mode).</description>
  <maintainer email="hhbus-dev@hhbus.org">hhbus developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hhbus_common</exec_depend>
  <exec_depend>hhbus_node_shell</exec_depend>
  <exec_depend>hhbus_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
    <!-- Python dependencies with no rosdep key in ros/rosdistro (rosdep/python.yaml): pip installs
         them, pinned in requirements.txt (tests/test_package_xml.py) -->
    <hhbus_pip_depend>fmpy</hhbus_pip_depend>
    <hhbus_pip_depend>pythonfmu</hhbus_pip_depend>
  </export>
</package>
