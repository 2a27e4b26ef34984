cmake_minimum_required(VERSION 3.8)
project(photonic_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Photocurrents.msg"
  "msg/DetectorLayout.msg"
  "msg/ReceiverReadings.msg"
  "msg/HeaterCommand.msg"
  "msg/SectionState.msg"
  "msg/SectionConfig.msg"
  "msg/GroundTruth.msg"
  "msg/PassiveModel.msg"
  "srv/SetTarget.srv"
  "srv/SetPower.srv"
  "srv/SetInputVector.srv"
  "srv/InjectDisturbance.srv"
  "srv/MatrixVectorProduct.srv"
  "srv/Verify.srv"
  "srv/Characterise.srv"
  "srv/GetHeaterVoltages.srv"
  "action/ProgramMesh.action"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
