# Controllers for the sff_twin arm behind joint_state_topic_hardware_interface/JointStateTopicSystem
# (sff_twin.urdf.xacro with motor_command:=effort). Load one of effort_controller and
# trajectory_controller at a time: both claim motor_joint/effort.
controller_manager:
  ros__parameters:
    update_rate: 500  # Hz: the cycle the PD gains below were measured at

    # Publishes every state interface of the hardware (motor, hub, tip) on /joint_states;
    # the twin's own joint_states are in its namespace (twin_ns in the URDF).
    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

    effort_controller:
      type: forward_command_controller/ForwardCommandController

    trajectory_controller:
      type: joint_trajectory_controller/JointTrajectoryController

# std_msgs/Float64MultiArray on /effort_controller/commands: data = [torque N m].
effort_controller:
  ros__parameters:
    joints: [motor_joint]
    interface_name: effort

# Trajectories of the motor angle, tracked on effort: torque = p (q_ref - q) + d (q_ref' - q').
# p = 3 N m/rad, d = 2.5 N m s/rad: the PD that takes the motor 0.5 rad and holds it within
# 2 % in 1.9 s through the topic contract at 500 Hz, 0.4 % overshoot
# (tests/ros_topic_hardware.rs). On a 0.5 rad trajectory of 3 s the tip deflects at most
# 11 mm (README.md beside this file). A larger d is limited by the loop's delay: the motor's
# own inertia (1.6e-2 kg m^2) behind d crosses over at d/Jm rad/s.
trajectory_controller:
  ros__parameters:
    joints: [motor_joint]
    command_interfaces: [effort]
    state_interfaces: [position, velocity]
    allow_partial_joints_goal: false
    gains:
      motor_joint: {p: 3.0, i: 0.0, d: 2.5, i_clamp: 0.0, ff_velocity_scale: 0.0}
    constraints:
      stopped_velocity_tolerance: 0.01
      goal_time: 3.0
      motor_joint: {trajectory: 0.2, goal: 0.01}
