<?xml version="1.0"?>
<package format="3">
  <name>sff_twin_msgs</name>
  <version>0.1.0</version>
  <description>
    Messages and services of the sff_twin digital twin of a single flexible-link,
    flexible-joint manipulator: tip deflection, natural frequencies, the readings
    of its simulated sensors, and the natural-frequency, one-shot torque and
    single-step services.
  </description>
  <maintainer email="maintainers@sff-twin.invalid">sff_twin maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
