//! The QoS profile a topic was offered with, in the rosbag2 version-9 layout.
//!
//! rosbag2 (Jazzy) stores the offered profiles twice: in `metadata.yaml` as a YAML sequence under
//! `offered_qos_profiles`, and in each MCAP channel's metadata `offered_qos_profiles` as the same
//! sequence dumped to a YAML string. Enum values are lower-case names (`keep_last`, `reliable`,
//! `volatile`, `automatic`); an unset duration is the infinite `rmw_time_t`
//! `{sec: 9223372036, nsec: 854775807}`.

use std::fmt::Write as _;
use std::time::Duration;

/// History policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    /// Keep the last `depth` samples.
    KeepLast,
    /// Keep all samples.
    KeepAll,
}

/// Reliability policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// Retransmit until acknowledged.
    Reliable,
    /// Send once.
    BestEffort,
}

/// Durability policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Late joiners get nothing old.
    Volatile,
    /// Late joiners get the last `depth` samples.
    TransientLocal,
}

/// Liveliness policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveliness {
    /// Asserted by the middleware.
    Automatic,
    /// Asserted by publishing.
    ManualByTopic,
}

/// An offered QoS profile, as `ros2 bag record` stores it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QosProfile {
    /// History kind.
    pub history: History,
    /// History depth \[samples\] (ignored for `KeepAll`).
    pub depth: u32,
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// Deadline, `None` = infinite.
    pub deadline: Option<Duration>,
    /// Lifespan, `None` = infinite.
    pub lifespan: Option<Duration>,
    /// Liveliness.
    pub liveliness: Liveliness,
    /// Liveliness lease duration, `None` = infinite.
    pub liveliness_lease_duration: Option<Duration>,
    /// `avoid_ros_namespace_conventions`.
    pub avoid_ros_namespace_conventions: bool,
}

impl Default for QosProfile {
    /// rclcpp's default publisher profile: keep last 10, reliable, volatile.
    fn default() -> Self {
        Self::reliable(10)
    }
}

impl QosProfile {
    /// Keep last `depth`, reliable, volatile, everything else default.
    pub fn reliable(depth: u32) -> Self {
        Self {
            history: History::KeepLast,
            depth,
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            deadline: None,
            lifespan: None,
            liveliness: Liveliness::Automatic,
            liveliness_lease_duration: None,
            avoid_ros_namespace_conventions: false,
        }
    }

    /// Keep last `depth`, best effort, volatile (e.g. `/clock`: depth 1).
    pub fn best_effort(depth: u32) -> Self {
        Self {
            reliability: Reliability::BestEffort,
            ..Self::reliable(depth)
        }
    }

    /// The same profile with transient-local durability.
    pub fn transient_local(self) -> Self {
        Self {
            durability: Durability::TransientLocal,
            ..self
        }
    }

    /// Writes this profile as one entry of a YAML block sequence, each line prefixed by `indent`.
    pub(crate) fn write_yaml_entry(&self, out: &mut String, indent: &str) {
        let history = match self.history {
            History::KeepLast => "keep_last",
            History::KeepAll => "keep_all",
        };
        let reliability = match self.reliability {
            Reliability::Reliable => "reliable",
            Reliability::BestEffort => "best_effort",
        };
        let durability = match self.durability {
            Durability::Volatile => "volatile",
            Durability::TransientLocal => "transient_local",
        };
        let liveliness = match self.liveliness {
            Liveliness::Automatic => "automatic",
            Liveliness::ManualByTopic => "manual_by_topic",
        };
        let time = |out: &mut String, key: &str, d: Option<Duration>| {
            // rmw's RMW_DURATION_INFINITE as rmw_time_t.
            let (sec, nsec) = d.map_or((9_223_372_036, 854_775_807), |d| {
                (d.as_secs(), u64::from(d.subsec_nanos()))
            });
            let _ = write!(
                out,
                "{indent}  {key}:\n{indent}    sec: {sec}\n{indent}    nsec: {nsec}\n"
            );
        };
        let _ = write!(
            out,
            "{indent}- history: {history}\n{indent}  depth: {}\n{indent}  reliability: \
             {reliability}\n{indent}  durability: {durability}\n",
            self.depth
        );
        time(out, "deadline", self.deadline);
        time(out, "lifespan", self.lifespan);
        let _ = writeln!(out, "{indent}  liveliness: {liveliness}");
        time(
            out,
            "liveliness_lease_duration",
            self.liveliness_lease_duration,
        );
        let _ = writeln!(
            out,
            "{indent}  avoid_ros_namespace_conventions: {}",
            self.avoid_ros_namespace_conventions
        );
    }
}

/// The MCAP channel metadata value `offered_qos_profiles`: the profile list as a YAML document
/// (no trailing newline, as yaml-cpp's `Dump` writes it).
pub fn qos_yaml_string(profiles: &[QosProfile]) -> String {
    if profiles.is_empty() {
        return "[]".to_owned();
    }
    let mut out = String::new();
    for p in profiles {
        p.write_yaml_entry(&mut out, "");
    }
    out.truncate(out.trim_end().len());
    out
}
