<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>photonic_chip_node</name>
  <version>0.1.0</version>
  <description>
    ROS 2 node that simulates the photonic integrated circuit: heaters, couplers, transparent photodetectors, coherent receivers, /clock.
  </description>
  <maintainer email="maintainers@photonic-mesh.invalid">photonic_mesh maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>photonic_interfaces</exec_depend>
  <exec_depend>photonic_mesh</exec_depend>
  <exec_depend>photonic_ros</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>ament_index_python</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
