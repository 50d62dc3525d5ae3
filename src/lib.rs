//! otm_sim: advection-diffusion by the Optimal Transportation Meshfree (OTM) particle method
//! (Fedeli, Pandolfi, Ortiz), streamed to ROS 2 tools.
//!
//! Layering (held by a grep in `.ci/run`):
//! - [`solver`] and [`mesh`]: the numerical core. No I/O, no ROS, no MCAP, no YAML.
//! - [`config`]: scene files and ROS 2 parameter files (the only YAML parser).
//! - [`msgs`]: ROS 2 message types and their definitions (`msg/` is the source of truth).
//! - [`recorder`]: rosbag2-compatible MCAP bags (the only user of `mcap`).
//! - [`ros`]: the ROS 2 node (the only user of `ros2-client` / `rustdds`, with the replay
//!   command in [`app`]).
//! - [`app`]: the command line, the headless runner, recording glue and replay.
//! - [`study`]: the speed/accuracy study and its baselines.

pub mod app;
pub mod config;
pub mod mesh;
pub mod msgs;
pub mod recorder;
pub mod ros;
pub mod solver;
pub mod study;

#[cfg(test)]
mod fuzz_tests;
