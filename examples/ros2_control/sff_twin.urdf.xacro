<?xml version="1.0"?>
<!--
  The sff_twin arm as ros2_control hardware through the topic hardware interface
  (joint_state_topic_hardware_interface/JointStateTopicSystem): the twin, started with
  topic_hardware.enabled:=true in the namespace twin_ns, is the hardware behind a real
  controller_manager. See README.md beside this file.

  Joints, in the order the interface lists them in every command message:
  - motor_joint (revolute): the motor angle; its one command interface (motor_command:
    effort, the torque [N m], or velocity, the twin's speed servo set-point [rad/s]);
  - hub_joint (revolute): the hub angle, state-only (its effort is the joint spring's torque);
  - tip_joint (prismatic, along the link's normal at the tip): the tip deflection w(L) [m]
    and its rate, state-only (effort 0).
  The geometry is the default arm (config/default.yaml): link length 1 m, hub radius 0.05 m.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="sff_twin">
  <xacro:arg name="twin_ns" default="/twin"/>
  <xacro:arg name="motor_command" default="effort"/>
  <xacro:property name="link_length" value="1.0"/>
  <xacro:property name="hub_radius" value="0.05"/>
  <xacro:property name="torque_limit" value="5.0"/>

  <link name="base_link"/>
  <link name="rotor"/>
  <link name="link">
    <visual>
      <origin xyz="${hub_radius + link_length / 2} 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="${link_length} 0.003 0.04"/>
      </geometry>
    </visual>
  </link>
  <link name="tip"/>

  <joint name="motor_joint" type="revolute">
    <parent link="base_link"/>
    <child link="rotor"/>
    <origin xyz="0 0 -0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1e6" upper="1e6" effort="${torque_limit}" velocity="1e3"/>
  </joint>
  <joint name="hub_joint" type="revolute">
    <parent link="base_link"/>
    <child link="link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1e6" upper="1e6" effort="${torque_limit}" velocity="1e3"/>
  </joint>
  <joint name="tip_joint" type="prismatic">
    <parent link="link"/>
    <child link="tip"/>
    <origin xyz="${hub_radius + link_length} 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="0" velocity="1e3"/>
  </joint>

  <ros2_control name="sff_twin" type="system">
    <hardware>
      <plugin>joint_state_topic_hardware_interface/JointStateTopicSystem</plugin>
      <!-- The twin's topic_hardware.command_topic and .state_topic, in its namespace. -->
      <param name="joint_commands_topic">$(arg twin_ns)/robot_joint_commands</param>
      <param name="joint_states_topic">$(arg twin_ns)/robot_joint_states</param>
      <!-- write() skips a command whose summed |state - command| is at most this (1e-5 by
           default). The twin reports the torque it applies as the motor's effort, so a held
           command would not be re-sent and the twin's deadman (command.timeout_s) would cut
           it; -1 sends every cycle's command. -->
      <param name="trigger_joint_command_threshold">-1</param>
    </hardware>
    <joint name="motor_joint">
      <command_interface name="$(arg motor_command)"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="effort"/>
    </joint>
    <joint name="hub_joint">
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="effort"/>
    </joint>
    <joint name="tip_joint">
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
  </ros2_control>
</robot>
