//! Configuration: the ROS parameter file, validation and `-p` overrides.
