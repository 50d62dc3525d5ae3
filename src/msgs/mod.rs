//! ROS 2 message types of otm_sim, with their definitions, RIHS01 type hashes and CDR encoding.
//!
//! Every type implements [`RosMessage`]: it knows its ROS name (`sensor_msgs/msg/PointCloud2`), its
//! DDS type name (`sensor_msgs::msg::dds_::PointCloud2_`), its `.msg` definition, the MCAP
//! `ros2msg` schema text (root and dependencies, as rosbag2 writes it) and its RIHS01 hash (as
//! Jazzy computes it). The structs are serde types whose field order is the `.msg` order, so that
//! ros2-client (which serialises with the same `cdr-encoding` crate as [`RosMessage::to_cdr`]) publishes them
//! and the recorder encodes them byte for byte alike.
//!
//! Definitions: the standard types are field lists in `src/msgs/defs/<pkg>/msg/<Type>.msg` (copied
//! from Jazzy); ours come from the interface package `msg/msg/*.msg` (package `otm_msgs`), the
//! single source of truth. Both are embedded with `include_str!`.
//!
//! ```
//! use otm_sim::msgs::{Header, PointCloud2, RosMessage, Time};
//! let cloud = PointCloud2::from_columns(
//!     Header { stamp: Time::from_seconds(1.5), frame_id: "world".into() },
//!     &[("x", &[0.0, 1.0][..]), ("y", &[2.0, 3.0][..])],
//! ).unwrap();
//! assert_eq!(PointCloud2::ROS_NAME, "sensor_msgs/msg/PointCloud2");
//! assert_eq!(PointCloud2::dds_type_name(), "sensor_msgs::msg::dds_::PointCloud2_");
//! assert!(PointCloud2::type_hash().starts_with("RIHS01_"));
//! let bytes = cloud.to_cdr().unwrap();            // with the 4-byte encapsulation header
//! assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
//! assert_eq!(PointCloud2::from_cdr(&bytes).unwrap(), cloud);
//! ```

pub mod definition;
mod types;

pub mod rcl_srv;
pub mod sim_srv;

#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::fmt;
use std::sync::OnceLock;

use byteorder::LittleEndian;
use serde::Serialize;
use serde::de::DeserializeOwned;

pub use types::*;

use definition::Library;

/// The CDR encapsulation header of XCDR1 little-endian data (`CDR_LE`, options 0).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Every definition the crate knows, `(pkg/msg/Type, .msg text)`.
pub const DEFINITIONS: &[(&str, &str)] = &[
    (
        "builtin_interfaces/msg/Time",
        include_str!("defs/builtin_interfaces/msg/Time.msg"),
    ),
    (
        "std_msgs/msg/Header",
        include_str!("defs/std_msgs/msg/Header.msg"),
    ),
    (
        "sensor_msgs/msg/PointField",
        include_str!("defs/sensor_msgs/msg/PointField.msg"),
    ),
    (
        "sensor_msgs/msg/PointCloud2",
        include_str!("defs/sensor_msgs/msg/PointCloud2.msg"),
    ),
    (
        "diagnostic_msgs/msg/KeyValue",
        include_str!("defs/diagnostic_msgs/msg/KeyValue.msg"),
    ),
    (
        "diagnostic_msgs/msg/DiagnosticStatus",
        include_str!("defs/diagnostic_msgs/msg/DiagnosticStatus.msg"),
    ),
    (
        "diagnostic_msgs/msg/DiagnosticArray",
        include_str!("defs/diagnostic_msgs/msg/DiagnosticArray.msg"),
    ),
    (
        "rosgraph_msgs/msg/Clock",
        include_str!("defs/rosgraph_msgs/msg/Clock.msg"),
    ),
    (
        "rcl_interfaces/msg/ParameterType",
        include_str!("defs/rcl_interfaces/msg/ParameterType.msg"),
    ),
    (
        "rcl_interfaces/msg/ParameterValue",
        include_str!("defs/rcl_interfaces/msg/ParameterValue.msg"),
    ),
    (
        "rcl_interfaces/msg/Parameter",
        include_str!("defs/rcl_interfaces/msg/Parameter.msg"),
    ),
    (
        "rcl_interfaces/msg/ParameterEvent",
        include_str!("defs/rcl_interfaces/msg/ParameterEvent.msg"),
    ),
    (
        "rcl_interfaces/msg/Log",
        include_str!("defs/rcl_interfaces/msg/Log.msg"),
    ),
    (
        "otm_msgs/msg/SolverStatus",
        include_str!("../../msg/msg/SolverStatus.msg"),
    ),
];

struct Derived {
    schema: String,
    hash: String,
}

fn library() -> &'static (Library, BTreeMap<&'static str, Derived>) {
    static LIBRARY: OnceLock<(Library, BTreeMap<&'static str, Derived>)> = OnceLock::new();
    LIBRARY.get_or_init(|| {
        // The definitions are compiled in and checked by the unit tests: a failure is a bug.
        let lib = Library::new(DEFINITIONS.iter().copied())
            .unwrap_or_else(|e| panic!("embedded message definitions: {e}"));
        let derived = DEFINITIONS
            .iter()
            .map(|(name, _)| {
                let schema = lib.schema_text(name).expect("resolved by Library::new");
                let hash = lib.type_hash(name).expect("resolved by Library::new");
                (*name, Derived { schema, hash })
            })
            .collect();
        (lib, derived)
    })
}

/// The parsed definitions of every known type.
pub fn definitions() -> &'static Library {
    &library().0
}

/// The MCAP `ros2msg` schema text of a known type `pkg/msg/Type` (see [`RosMessage::schema_text`]).
pub fn schema_text(ros_name: &str) -> Option<&'static str> {
    library().1.get(ros_name).map(|d| d.schema.as_str())
}

/// The RIHS01 hash of a known type `pkg/msg/Type` (see [`RosMessage::type_hash`]).
pub fn type_hash(ros_name: &str) -> Option<&'static str> {
    library().1.get(ros_name).map(|d| d.hash.as_str())
}

fn derived(ros_name: &str) -> &'static Derived {
    library()
        .1
        .get(ros_name)
        .unwrap_or_else(|| panic!("{ros_name} is not in msgs::DEFINITIONS"))
}

/// A CDR encoding or decoding failure.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// The serializer failed.
    #[error("CDR encoding of {type_name} failed: {source}")]
    Encode {
        /// `pkg/msg/Type`.
        type_name: &'static str,
        /// The cdr-encoding error.
        source: cdr_encoding::Error,
    },
    /// Data shorter than the encapsulation header, or not little-endian CDR.
    #[error("{type_name}: bad CDR encapsulation header {header:02x?} (want 00 01 00 00)")]
    Header {
        /// `pkg/msg/Type`.
        type_name: &'static str,
        /// The first (up to) 4 bytes.
        header: Vec<u8>,
    },
    /// The body did not decode.
    #[error("CDR decoding of {type_name} failed: {source}")]
    Decode {
        /// `pkg/msg/Type`.
        type_name: &'static str,
        /// The cdr-encoding error.
        source: cdr_encoding::Error,
    },
}

/// A ROS 2 message type with its definition.
pub trait RosMessage:
    Serialize + DeserializeOwned + Clone + fmt::Debug + PartialEq + Send + Sync + 'static
{
    /// The ROS name, `pkg/msg/Type`.
    const ROS_NAME: &'static str;

    /// The package, `pkg`.
    fn package() -> &'static str {
        Self::ROS_NAME.split('/').next().unwrap_or_default()
    }

    /// The bare type name, `Type`.
    fn type_name() -> &'static str {
        Self::ROS_NAME.rsplit('/').next().unwrap_or_default()
    }

    /// The DDS type name, `pkg::msg::dds_::Type_`.
    fn dds_type_name() -> String {
        format!("{}::msg::dds_::{}_", Self::package(), Self::type_name())
    }

    /// The `.msg` text of this type alone.
    fn definition() -> &'static str {
        definitions()
            .text(Self::ROS_NAME)
            .unwrap_or_else(|| panic!("{} is not in msgs::DEFINITIONS", Self::ROS_NAME))
    }

    /// The MCAP `ros2msg` schema data: the root definition, then every dependency once.
    fn schema_text() -> &'static str {
        &derived(Self::ROS_NAME).schema
    }

    /// The RIHS01 type hash, `RIHS01_<64 hex>`.
    fn type_hash() -> &'static str {
        &derived(Self::ROS_NAME).hash
    }

    /// A guess of the encoded size \[bytes\], to size buffers (exact size not needed).
    fn cdr_size_hint(&self) -> usize {
        256
    }

    /// The CDR encoding with the encapsulation header, as on the wire and in a rosbag2 bag.
    fn to_cdr(&self) -> Result<Vec<u8>, CdrError> {
        let mut out = Vec::with_capacity(self.cdr_size_hint());
        self.write_cdr(&mut out)?;
        Ok(out)
    }

    /// Appends the CDR encoding (with the encapsulation header) to `out`.
    fn write_cdr(&self, out: &mut Vec<u8>) -> Result<(), CdrError> {
        out.extend_from_slice(&CDR_LE_HEADER);
        // The serializer aligns relative to its own byte count, which starts at the body, as CDR
        // alignment does (the encapsulation header is not counted).
        cdr_encoding::to_writer::<_, LittleEndian, _>(&mut *out, self).map_err(|source| {
            CdrError::Encode {
                type_name: Self::ROS_NAME,
                source,
            }
        })
    }

    /// Decodes CDR data with the encapsulation header.
    fn from_cdr(bytes: &[u8]) -> Result<Self, CdrError> {
        if bytes.len() < 4 || bytes[..4] != CDR_LE_HEADER {
            return Err(CdrError::Header {
                type_name: Self::ROS_NAME,
                header: bytes[..bytes.len().min(4)].to_vec(),
            });
        }
        cdr_encoding::from_bytes::<Self, LittleEndian>(&bytes[4..])
            .map(|(v, _)| v)
            .map_err(|source| CdrError::Decode {
                type_name: Self::ROS_NAME,
                source,
            })
    }
}

/// A message of any type that otm_sim publishes, decoded from a bag (for replay).
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs)]
pub enum AnyMessage {
    PointCloud2(PointCloud2),
    DiagnosticArray(DiagnosticArray),
    Clock(Clock),
    ParameterEvent(ParameterEvent),
    Log(Log),
    /// Boxed: 3x the size of the other variants.
    SolverStatus(Box<SolverStatus>),
}

impl AnyMessage {
    /// Decodes CDR data (with the encapsulation header) of the type `pkg/msg/Type`; `Ok(None)`
    /// for a type otm_sim does not publish.
    pub fn from_cdr(type_name: &str, data: &[u8]) -> Result<Option<Self>, CdrError> {
        Ok(Some(match type_name {
            PointCloud2::ROS_NAME => Self::PointCloud2(PointCloud2::from_cdr(data)?),
            DiagnosticArray::ROS_NAME => Self::DiagnosticArray(DiagnosticArray::from_cdr(data)?),
            Clock::ROS_NAME => Self::Clock(Clock::from_cdr(data)?),
            ParameterEvent::ROS_NAME => Self::ParameterEvent(ParameterEvent::from_cdr(data)?),
            Log::ROS_NAME => Self::Log(Log::from_cdr(data)?),
            SolverStatus::ROS_NAME => Self::SolverStatus(Box::new(SolverStatus::from_cdr(data)?)),
            _ => return Ok(None),
        }))
    }
}

macro_rules! ros_message {
    ($($t:ty => $name:literal $({ $($body:tt)* })?),* $(,)?) => {
        $(impl RosMessage for $t {
            const ROS_NAME: &'static str = $name;
            $($($body)*)?
        })*
    };
}

ros_message! {
    Time => "builtin_interfaces/msg/Time",
    Header => "std_msgs/msg/Header",
    PointField => "sensor_msgs/msg/PointField",
    PointCloud2 => "sensor_msgs/msg/PointCloud2" {
        fn cdr_size_hint(&self) -> usize {
            self.data.len() + 64 * (self.fields.len() + 2) + self.header.frame_id.len()
        }
    },
    KeyValue => "diagnostic_msgs/msg/KeyValue",
    DiagnosticStatus => "diagnostic_msgs/msg/DiagnosticStatus",
    DiagnosticArray => "diagnostic_msgs/msg/DiagnosticArray",
    Clock => "rosgraph_msgs/msg/Clock",
    ParameterValue => "rcl_interfaces/msg/ParameterValue",
    Parameter => "rcl_interfaces/msg/Parameter",
    ParameterEvent => "rcl_interfaces/msg/ParameterEvent",
    Log => "rcl_interfaces/msg/Log",
    SolverStatus => "otm_msgs/msg/SolverStatus",
}
