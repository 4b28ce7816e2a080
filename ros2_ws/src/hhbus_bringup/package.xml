<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hhbus_bringup</name>
  <version>0.1.0</version>
  <description>Graph launcher, MCAP recorder, replay, reports and the hhbus command-line interface.</description>
  <maintainer email="hhbus-dev@hhbus.org">hhbus developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hhbus_common</exec_depend>
  <exec_depend>hhbus_plant</exec_depend>
  <exec_depend>hhbus_fuzzy</exec_depend>
  <exec_depend>hhbus_driver</exec_depend>
  <exec_depend>hhbus_hst_ctrl</exec_depend>
  <exec_depend>hhbus_analysis</exec_depend>
  <exec_depend>hhbus_node_shell</exec_depend>
  <exec_depend>hhbus_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <exec_depend>hhbus_can_bench</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
    <!-- Python dependencies with no rosdep key in ros/rosdistro (rosdep/python.yaml): pip installs
         them, pinned in requirements.txt (tests/test_package_xml.py) -->
    <hhbus_pip_depend>asammdf</hhbus_pip_depend>
    <hhbus_pip_depend>backports.zstd</hhbus_pip_depend>
    <hhbus_pip_depend>distributed</hhbus_pip_depend>
    <hhbus_pip_depend>fmpy</hhbus_pip_depend>
    <hhbus_pip_depend>foxglove-sdk</hhbus_pip_depend>
    <hhbus_pip_depend>lz4</hhbus_pip_depend>
    <hhbus_pip_depend>mcap</hhbus_pip_depend>
    <hhbus_pip_depend>pyarrow</hhbus_pip_depend>
    <hhbus_pip_depend>zstandard</hhbus_pip_depend>
  </export>
</package>
