<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hhbus_can_bench</name>
  <version>0.1.0</version>
  <description>The CAN link to an HST bench: the protocol as a DBC file, its codec (cantools, CRC-8 and alive counters), the gateway node that is the graph's plant over CAN (docs/plant_contract.md), and a bench simulator (the plant core behind a python-can bus).</description>
  <maintainer email="hhbus-dev@hhbus.org">hhbus developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hhbus_common</exec_depend>
  <exec_depend>hhbus_node_shell</exec_depend>
  <exec_depend>hhbus_plant</exec_depend>
  <exec_depend>hhbus_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>

  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
