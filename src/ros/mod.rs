//! The ROS 2 node (the only user of `ros2-client` / `rustdds`).

pub mod control;
pub mod delivery;
pub mod diagnostics;
pub mod launch;
pub mod messages;
pub mod node;
pub mod param_services;
pub mod params;
pub mod remap;
pub mod rosout;
pub mod service;
pub mod simulation;
pub mod tap;
pub mod tick_loop;
