//! The ROS 2 node (the only user of `ros2-client` / `rustdds`).
//!
//! - [`launch`]: the node's start-up (`otm_sim [--ros-args ...]`: parameters resolved, the scene's
//!   solver built, then [`node::run`]).
//! - [`node`]: the node itself: publishers, services, the loop that takes each tick's output.
//! - [`tick_loop`]: the simulation thread, the [`tick_loop::Simulation`] trait it drives and its
//!   pacing; [`simulation`]: the solver as that `Simulation`.
//! - [`params`], [`param_services`]: the parameters and their six `rcl_interfaces` services;
//!   [`control`]: the `simulation_interfaces` services; [`service`]: the service server under both.
//! - [`messages`], [`delivery`], [`diagnostics`], [`rosout`], [`remap`], [`tap`]: what the node
//!   publishes and how, under which names, and the seam to the recorder.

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
