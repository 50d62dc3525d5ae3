//! `metadata.yaml` (rosbag2 bag metadata, version 9, as Jazzy writes it).
//!
//! Emitted by hand rather than through a YAML serializer: the layout must be the one
//! rosbag2/yaml-cpp writes (block sequences indented under their key, `""` for empty strings,
//! `~` for empty `custom_data`, key order as in rosbag2's `convert<BagMetadata>::encode`), the
//! recorder layer must not pull in the YAML parser that the config layer owns, and every value
//! here is a number, a fixed keyword or a string that [`scalar`] quotes when it is not a plain
//! scalar. The tests parse the output with two independent readers.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::qos::QosProfile;

/// One topic of the bag.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    /// Full topic name.
    pub name: String,
    /// `pkg/msg/Type`.
    pub type_name: String,
    /// Offered QoS profiles.
    pub qos: Vec<QosProfile>,
    /// RIHS01 hash of the type.
    pub type_hash: String,
    /// Messages on this topic \[1\].
    pub message_count: u64,
}

/// One file of the bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileInfo {
    /// File name relative to the bag directory (`bag_0.mcap`).
    pub path: String,
    /// Earliest log time \[ns\].
    pub starting_time: u64,
    /// Latest minus earliest log time \[ns\].
    pub duration: u64,
    /// Messages in the file \[1\].
    pub message_count: u64,
}

/// Everything `metadata.yaml` holds.
#[derive(Debug, Clone, PartialEq)]
pub struct BagMetadata {
    /// Earliest log time \[ns\].
    pub starting_time: u64,
    /// Latest minus earliest log time \[ns\].
    pub duration: u64,
    /// Messages in the bag \[1\].
    pub message_count: u64,
    /// Topics in creation order.
    pub topics: Vec<TopicInfo>,
    /// Files in order.
    pub files: Vec<FileInfo>,
    /// `custom_data` key/values.
    pub custom_data: BTreeMap<String, String>,
    /// `ros_distro` (`jazzy`).
    pub ros_distro: String,
}

/// A YAML scalar for `s`: plain when that is unambiguous, else double-quoted and escaped.
pub(crate) fn scalar(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '/' | '.' | '-'))
        && s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_' || c == '/')
        && !matches!(
            s.to_ascii_lowercase().as_str(),
            "true" | "false" | "null" | "yes" | "no" | "on" | "off" | "y" | "n"
        );
    if plain {
        return s.to_owned();
    }
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\x{:02x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

impl BagMetadata {
    /// The mapping body (the value of `rosbag2_bagfile_information`), every line prefixed with
    /// `indent`.
    pub fn body_yaml(&self, indent: &str) -> String {
        let i = indent;
        let mut out = String::new();
        let _ = write!(
            out,
            "{i}version: 9\n{i}storage_identifier: mcap\n{i}duration:\n{i}  nanoseconds: {}\n\
             {i}starting_time:\n{i}  nanoseconds_since_epoch: {}\n{i}message_count: {}\n",
            self.duration, self.starting_time, self.message_count
        );
        if self.topics.is_empty() {
            let _ = writeln!(out, "{i}topics_with_message_count: []");
        } else {
            let _ = writeln!(out, "{i}topics_with_message_count:");
            for t in &self.topics {
                let _ = write!(
                    out,
                    "{i}  - topic_metadata:\n{i}      name: {}\n{i}      type: {}\n\
                     {i}      serialization_format: cdr\n",
                    scalar(&t.name),
                    scalar(&t.type_name)
                );
                if t.qos.is_empty() {
                    let _ = writeln!(out, "{i}      offered_qos_profiles: []");
                } else {
                    let _ = writeln!(out, "{i}      offered_qos_profiles:");
                    for q in &t.qos {
                        q.write_yaml_entry(&mut out, &format!("{i}        "));
                    }
                }
                let _ = write!(
                    out,
                    "{i}      type_description_hash: {}\n{i}    message_count: {}\n",
                    scalar(&t.type_hash),
                    t.message_count
                );
            }
        }
        let _ = write!(
            out,
            "{i}compression_format: \"\"\n{i}compression_mode: \"\"\n"
        );
        if self.files.is_empty() {
            let _ = write!(out, "{i}relative_file_paths: []\n{i}files: []\n");
        } else {
            let _ = writeln!(out, "{i}relative_file_paths:");
            for f in &self.files {
                let _ = writeln!(out, "{i}  - {}", scalar(&f.path));
            }
            let _ = writeln!(out, "{i}files:");
            for f in &self.files {
                let _ = write!(
                    out,
                    "{i}  - path: {}\n{i}    starting_time:\n{i}      nanoseconds_since_epoch: {}\n\
                     {i}    duration:\n{i}      nanoseconds: {}\n{i}    message_count: {}\n",
                    scalar(&f.path),
                    f.starting_time,
                    f.duration,
                    f.message_count
                );
            }
        }
        if self.custom_data.is_empty() {
            let _ = writeln!(out, "{i}custom_data: ~");
        } else {
            let _ = writeln!(out, "{i}custom_data:");
            for (k, v) in &self.custom_data {
                let _ = writeln!(out, "{i}  {}: {}", scalar(k), scalar(v));
            }
        }
        let _ = writeln!(out, "{i}ros_distro: {}", scalar(&self.ros_distro));
        out
    }

    /// The text of `metadata.yaml`.
    pub fn to_yaml(&self) -> String {
        format!("rosbag2_bagfile_information:\n{}", self.body_yaml("  "))
    }
}
