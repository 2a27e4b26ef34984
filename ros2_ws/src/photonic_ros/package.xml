<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>photonic_ros</name>
  <version>0.1.0</version>
  <description>
    Thin ROS glue shared by the project's nodes: topic and service names, QoS profiles, parameter helpers and the executor loop with clean shutdown.
  </description>
  <maintainer email="maintainers@photonic-mesh.invalid">photonic_mesh maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>photonic_interfaces</exec_depend>
  <exec_depend>photonic_mesh</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
