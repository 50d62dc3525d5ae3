# The part of simulation_interfaces 1.6.1 (ros-simulation/simulation_interfaces, Apache-2.0) that
# otm_sim serves: the interface files are upstream's, unchanged (LICENSE beside this file); this
# CMakeLists lists only them, so the package builds from the PyPI Jazzy wheels (which have no
# simulation_interfaces) without geometry_msgs/action_msgs. Built by tests/ros2/setup.sh.
cmake_minimum_required(VERSION 3.16)
project(simulation_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Result.msg"
  "msg/SimulationState.msg"
  "srv/GetSimulationState.srv"
  "srv/ResetSimulation.srv"
  "srv/SetSimulationState.srv"
  "srv/StepSimulation.srv"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
