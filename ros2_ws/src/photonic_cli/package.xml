<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>photonic_cli</name>
  <version>0.1.0</version>
  <description>
    The photonic command-line tool: starts the whole graph from one YAML config (photonic up), since ros2 launch is not on the wheel route.
  </description>
  <maintainer email="maintainers@photonic-mesh.invalid">photonic_mesh maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>photonic_interfaces</exec_depend>
  <exec_depend>photonic_mesh</exec_depend>
  <exec_depend>photonic_ros</exec_depend>
  <exec_depend>photonic_chip_node</exec_depend>
  <exec_depend>section_controller_node</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
