//! The configuration layer: scene files and ROS 2 arguments / parameter files. The only module that
//! parses YAML.

pub mod params_file;
pub mod ros_args;
pub mod scene;
pub mod scene_file;
