<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hhbus_common</name>
  <version>0.1.0</version>
  <description>The ROS-free base of hhbus: errors, atomic file writes, the figure writer, the sample dataclasses of the graph messages, the data-directory resolver. No rclpy.</description>
  <maintainer email="hhbus-dev@hhbus.org">hhbus developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
