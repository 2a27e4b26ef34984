<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>photonic_mesh</name>
  <version>0.1.0</version>
  <description>
    Pure physics and control library of the photonic mesh: MZI transfer matrices, Clements and Reck meshes, calibration vectors and the section feedback law. Never imports rclpy.
  </description>
  <maintainer email="maintainers@photonic-mesh.invalid">photonic_mesh maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
