//! The seam between the node and its recorder: what the node hands every published message to.
//! Its own file so that the node, the topic remapping and `/rosout` all import it and none of
//! them imports another through it.

use super::diagnostics::RecorderState;

/// Something that sees every message the node publishes (the recorder). `topic` is the full ROS
/// name after remapping (`/otm_sim/material_points`, `/diagnostics`, `/clock`, `/otm_sim/status`,
/// `/parameter_events`, `/rosout`), `ros_type` `pkg/msg/Type`, `cdr` the serialized message with
/// its 4-byte encapsulation header, `time_ns` the publish time \[ns since the Unix epoch\]. Called
/// on the node thread: it must not block for long (hand the bytes to a writer thread).
pub trait Tap: Send {
    /// One published message.
    fn message(&mut self, topic: &str, ros_type: &str, cdr: &[u8], time_ns: i64);
    /// The recorder's state for `/diagnostics`.
    fn state(&self) -> RecorderState;
}
