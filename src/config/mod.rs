//! The configuration layer: scene files and ROS 2 arguments / parameter files. The only module that
//! parses YAML.

pub mod scene;
