//! The node's log: each line goes to `/rosout` (ros2-client's writer, `rcl_interfaces/msg/Log`,
//! reliable, transient local), to the recorder as the very same message (so a bag holds the
//! node's `/rosout`), and to stderr in rclcpp's console format (`[WARN] [<unix time>] [<node>]:
//! <text>`).

use ros2_client::builtin_interfaces::Time as RosTime;
use ros2_client::ros2::LogLevel;
use ros2_client::{NodeLoggingHandle, RosoutRaw};

use super::tap::Tap;
use crate::msgs::{Log, RosMessage, Time, log_level};

/// The ROS name of the log topic.
pub const ROSOUT: &str = "/rosout";

/// Writes the node's log lines.
pub struct Rosout {
    handle: NodeLoggingHandle,
}

fn level_of(level: u8) -> (LogLevel, &'static str) {
    match level {
        l if l >= log_level::FATAL => (LogLevel::Fatal, "FATAL"),
        l if l >= log_level::ERROR => (LogLevel::Error, "ERROR"),
        l if l >= log_level::WARN => (LogLevel::Warn, "WARN"),
        l if l >= log_level::INFO => (LogLevel::Info, "INFO"),
        _ => (LogLevel::Debug, "DEBUG"),
    }
}

impl Rosout {
    /// Logs through the node's `/rosout` writer.
    pub fn new(handle: NodeLoggingHandle) -> Self {
        Self { handle }
    }

    /// One log line at `level` (a [`log_level`] constant), stamped with the wall clock (as
    /// rclcpp without `use_sim_time`); `file` and `line` are the caller's.
    #[track_caller]
    pub fn log(&self, tap: &mut Option<Box<dyn Tap>>, level: u8, msg: &str) {
        let at = std::panic::Location::caller();
        let stamp = RosTime::now();
        let name = self.handle.base_name().to_owned();
        let (ros_level, label) = level_of(level);
        self.handle.rosout_raw(
            stamp,
            ros_level,
            &name,
            msg,
            at.file(),
            "otm_sim::ros::node::run",
            at.line(),
        );
        let nanos = stamp.to_nanos();
        if let Some(t) = tap.as_mut() {
            let m = Log {
                stamp: Time::from_nanos(nanos),
                level: ros_level as u8,
                name: name.clone(),
                msg: msg.to_owned(),
                file: at.file().to_owned(),
                function: "otm_sim::ros::node::run".to_owned(),
                line: at.line(),
            };
            if let Ok(bytes) = m.to_cdr() {
                t.message(ROSOUT, Log::ROS_NAME, &bytes, nanos);
            }
        }
        eprintln!("[{label}] [{:.9}] [{name}]: {msg}", nanos as f64 * 1e-9);
    }
}
