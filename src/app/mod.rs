//! The applications behind the `otm_sim` binary: the command line, the headless runner (and, in
//! [`crate::ros`], the node).

pub mod allocator;
pub mod bag_output;
pub mod cli;
pub mod headless;
pub mod histories;
pub mod node_recording;
pub mod replay;
pub mod signals;
