//! Configuration: scene files and ROS 2 parameter files (the only YAML parser in the crate).

pub mod params_file;
pub mod ros_args;
