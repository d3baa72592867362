<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for ROS 2 processes that PUBLISH commands to the sff_twin node
  (ros2 topic pub, rclpy / rclcpp controllers using rmw_fastrtps_cpp).

  Why: a reliable Fast DDS writer that sends a sample before the twin's reader (RustDDS) has
  created its proxy for that writer has the sample dropped on the reader side; Fast DDS then
  repairs it only at its next periodic HEARTBEAT, 3 s later by default. A publisher that exits
  sooner (`ros2 topic pub ++once` stays 0.1 s) loses the command. With a 20 ms writer
  heartbeat the repair starts within 20 ms of the twin's reader matching the writer, before
  such a publisher exits. The twin itself asks a newly matched writer for its first sample
  too, so this profile is a second way to the same repair, not a guarantee: how soon the
  twin matches the writer is set by the publisher's Fast DDS discovery (it answers a request
  for its writer list after a fixed 100 ms), which no profile changes.
  Measured with the twin running: 98 of 100 with this profile and 97 of 100 without it, back
  to back; 27 of 30 beside other tests.
  Where a command must never be lost, call the twin's set_torque service instead.

  Use, in the shell that starts the publisher (nothing changes in the publisher's code):
    export FASTDDS_DEFAULT_PROFILES_FILE=/path/to/sff_twin/config/fastdds_publisher_profile.xml
    ros2 topic pub ++once /torque_cmd std_msgs/msg/Float64 "{data: 0.2}"
  (read ++ as two hyphens: XML comments cannot contain them.)

  It only shortens the heartbeat period of the data writers the process creates (and gives
  them a short initial heartbeat delay); every other setting keeps the Fast DDS default. The
  cost is one small HEARTBEAT submessage per reliable writer every 20 ms.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="sff_twin_publisher" is_default_profile="true">
      <times>
        <initial_heartbeat_delay>
          <sec>0</sec>
          <nanosec>5000000</nanosec>
        </initial_heartbeat_delay>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>20000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
