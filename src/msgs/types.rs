//! The message structs. Field order and types follow the `.msg` files exactly (CDR is positional);
//! `tests.rs` checks that. `uint8[]` / `byte[]` fields go through `serde_bytes` so that CDR writes
//! them as one block (length + raw bytes, the same wire format as a sequence of octets).

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`: a ROS time, seconds and nanoseconds.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default, PartialOrd, Ord)]
pub struct Time {
    /// Whole seconds \[s\].
    pub sec: i32,
    /// Nanoseconds, in [0, 1e9) \[ns\].
    pub nanosec: u32,
}

impl Time {
    /// The time `seconds` \[s\], rounded to the nearest nanosecond; saturates outside the `i32`
    /// range of seconds, NaN gives zero.
    pub fn from_seconds(seconds: f64) -> Self {
        Self::from_nanos((seconds * 1e9).round() as i64)
    }

    /// The time `nanos` \[ns\] (saturating at the `i32` range of seconds).
    pub fn from_nanos(nanos: i64) -> Self {
        let sec = nanos.div_euclid(1_000_000_000);
        let nanosec = nanos.rem_euclid(1_000_000_000) as u32;
        match i32::try_from(sec) {
            Ok(sec) => Self { sec, nanosec },
            Err(_) if sec < 0 => Self {
                sec: i32::MIN,
                nanosec: 0,
            },
            Err(_) => Self {
                sec: i32::MAX,
                nanosec: 999_999_999,
            },
        }
    }

    /// Nanoseconds since zero \[ns\].
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// Seconds since zero \[s\].
    pub fn as_seconds(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`: stamp and frame.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct Header {
    /// Time of the data.
    pub stamp: Time,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

/// `sensor_msgs/msg/PointField`: one channel of a point cloud.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct PointField {
    /// Channel name (`x`, `density`, ...).
    pub name: String,
    /// Byte offset inside a point \[bytes\].
    pub offset: u32,
    /// One of the `point_field::*` datatype constants.
    pub datatype: u8,
    /// Number of elements \[1\].
    pub count: u32,
}

/// Datatype constants of `sensor_msgs/msg/PointField`.
pub mod point_field {
    /// `INT8`.
    pub const INT8: u8 = 1;
    /// `UINT8`.
    pub const UINT8: u8 = 2;
    /// `INT16`.
    pub const INT16: u8 = 3;
    /// `UINT16`.
    pub const UINT16: u8 = 4;
    /// `INT32`.
    pub const INT32: u8 = 5;
    /// `UINT32`.
    pub const UINT32: u8 = 6;
    /// `FLOAT32`.
    pub const FLOAT32: u8 = 7;
    /// `FLOAT64`.
    pub const FLOAT64: u8 = 8;
}

/// `sensor_msgs/msg/PointCloud2`: a point cloud as a packed byte array.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct PointCloud2 {
    /// Stamp and frame of the cloud.
    pub header: Header,
    /// Rows (1 for an unorganised cloud).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// Channel layout of one point.
    pub fields: Vec<PointField>,
    /// Byte order of `data`.
    pub is_bigendian: bool,
    /// Bytes per point \[bytes\].
    pub point_step: u32,
    /// Bytes per row \[bytes\].
    pub row_step: u32,
    /// `height * row_step` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
    /// True if no point holds an invalid (NaN / inf) value.
    pub is_dense: bool,
}

/// A cloud that [`PointCloud2::from_columns`] cannot build.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CloudError {
    /// Columns of different lengths.
    #[error("column '{name}' has {len} values, column '{first}' has {expected}")]
    Length {
        /// The offending column.
        name: String,
        /// Its length.
        len: usize,
        /// The first column's name.
        first: String,
        /// The first column's length.
        expected: usize,
    },
    /// More points or bytes than the message's `uint32` fields can hold.
    #[error("{points} points of {point_step} bytes do not fit the uint32 fields of PointCloud2")]
    TooLarge {
        /// Number of points.
        points: usize,
        /// Bytes per point.
        point_step: usize,
    },
}

impl PointCloud2 {
    /// An unorganised (height 1), little-endian cloud with one FLOAT32 field per column, packed in
    /// column order (`point_step = 4 * columns`). `is_dense` is true when every value is finite.
    /// Values are converted to f32 (round to nearest).
    pub fn from_columns(header: Header, columns: &[(&str, &[f64])]) -> Result<Self, CloudError> {
        let points = columns.first().map_or(0, |(_, c)| c.len());
        if let Some((first, _)) = columns.first() {
            for (name, col) in columns {
                if col.len() != points {
                    return Err(CloudError::Length {
                        name: (*name).to_owned(),
                        len: col.len(),
                        first: (*first).to_owned(),
                        expected: points,
                    });
                }
            }
        }
        let point_step = 4 * columns.len();
        let too_large = || CloudError::TooLarge { points, point_step };
        let row_step = points.checked_mul(point_step).ok_or_else(too_large)?;
        let width = u32::try_from(points).map_err(|_| too_large())?;
        let row_step_u32 = u32::try_from(row_step).map_err(|_| too_large())?;
        let fields = columns
            .iter()
            .enumerate()
            .map(|(i, (name, _))| PointField {
                name: (*name).to_owned(),
                offset: 4 * i as u32,
                datatype: point_field::FLOAT32,
                count: 1,
            })
            .collect();
        let mut data = vec![0u8; row_step];
        let mut is_dense = true;
        for (c, (_, col)) in columns.iter().enumerate() {
            for (p, &v) in col.iter().enumerate() {
                let v = v as f32;
                is_dense &= v.is_finite();
                let at = p * point_step + 4 * c;
                data[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        Ok(Self {
            header,
            height: 1,
            width,
            fields,
            is_bigendian: false,
            point_step: point_step as u32,
            row_step: row_step_u32,
            data,
            is_dense,
        })
    }
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct KeyValue {
    /// Key (with the unit, by our convention: `dt [s]`).
    pub key: String,
    /// Value as text.
    pub value: String,
}

/// Level constants of `diagnostic_msgs/msg/DiagnosticStatus`.
pub mod diagnostic_level {
    /// `OK`.
    pub const OK: u8 = 0;
    /// `WARN`.
    pub const WARN: u8 = 1;
    /// `ERROR`.
    pub const ERROR: u8 = 2;
    /// `STALE`.
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticStatus`: the state of one task.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct DiagnosticStatus {
    /// One of the `diagnostic_level::*` constants.
    pub level: u8,
    /// Task name (`otm_sim: solver`).
    pub name: String,
    /// Summary, the reason for a non-OK level.
    pub message: String,
    /// Hardware (or instance) id.
    pub hardware_id: String,
    /// Values.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct DiagnosticArray {
    /// Stamp of the report.
    pub header: Header,
    /// One status per task.
    pub status: Vec<DiagnosticStatus>,
}

/// `rosgraph_msgs/msg/Clock`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Clock {
    /// The current (simulation) time.
    pub clock: Time,
}

/// Constants of `rcl_interfaces/msg/ParameterType`.
pub mod parameter_type {
    /// `PARAMETER_NOT_SET`.
    pub const NOT_SET: u8 = 0;
    /// `PARAMETER_BOOL`.
    pub const BOOL: u8 = 1;
    /// `PARAMETER_INTEGER`.
    pub const INTEGER: u8 = 2;
    /// `PARAMETER_DOUBLE`.
    pub const DOUBLE: u8 = 3;
    /// `PARAMETER_STRING`.
    pub const STRING: u8 = 4;
    /// `PARAMETER_BYTE_ARRAY`.
    pub const BYTE_ARRAY: u8 = 5;
    /// `PARAMETER_BOOL_ARRAY`.
    pub const BOOL_ARRAY: u8 = 6;
    /// `PARAMETER_INTEGER_ARRAY`.
    pub const INTEGER_ARRAY: u8 = 7;
    /// `PARAMETER_DOUBLE_ARRAY`.
    pub const DOUBLE_ARRAY: u8 = 8;
    /// `PARAMETER_STRING_ARRAY`.
    pub const STRING_ARRAY: u8 = 9;
}

/// `rcl_interfaces/msg/ParameterValue`: a tagged union; `type` says which member is valid.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ParameterValue {
    /// One of the `parameter_type::*` constants.
    #[serde(rename = "type")]
    pub type_: u8,
    /// Valid if `type_ == BOOL`.
    pub bool_value: bool,
    /// Valid if `type_ == INTEGER`.
    pub integer_value: i64,
    /// Valid if `type_ == DOUBLE`.
    pub double_value: f64,
    /// Valid if `type_ == STRING`.
    pub string_value: String,
    /// Valid if `type_ == BYTE_ARRAY`.
    #[serde(with = "serde_bytes")]
    pub byte_array_value: Vec<u8>,
    /// Valid if `type_ == BOOL_ARRAY`.
    pub bool_array_value: Vec<bool>,
    /// Valid if `type_ == INTEGER_ARRAY`.
    pub integer_array_value: Vec<i64>,
    /// Valid if `type_ == DOUBLE_ARRAY`.
    pub double_array_value: Vec<f64>,
    /// Valid if `type_ == STRING_ARRAY`.
    pub string_array_value: Vec<String>,
}

impl ParameterValue {
    /// A `PARAMETER_BOOL`.
    pub fn bool(v: bool) -> Self {
        Self {
            type_: parameter_type::BOOL,
            bool_value: v,
            ..Self::default()
        }
    }
    /// A `PARAMETER_INTEGER`.
    pub fn integer(v: i64) -> Self {
        Self {
            type_: parameter_type::INTEGER,
            integer_value: v,
            ..Self::default()
        }
    }
    /// A `PARAMETER_DOUBLE`.
    pub fn double(v: f64) -> Self {
        Self {
            type_: parameter_type::DOUBLE,
            double_value: v,
            ..Self::default()
        }
    }
    /// A `PARAMETER_STRING`.
    pub fn string(v: impl Into<String>) -> Self {
        Self {
            type_: parameter_type::STRING,
            string_value: v.into(),
            ..Self::default()
        }
    }
    /// A `PARAMETER_DOUBLE_ARRAY`.
    pub fn double_array(v: Vec<f64>) -> Self {
        Self {
            type_: parameter_type::DOUBLE_ARRAY,
            double_array_value: v,
            ..Self::default()
        }
    }
}

/// `rcl_interfaces/msg/Parameter`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct Parameter {
    /// Parameter name.
    pub name: String,
    /// Its value.
    pub value: ParameterValue,
}

/// `rcl_interfaces/msg/ParameterEvent`, published on `/parameter_events`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ParameterEvent {
    /// Time of the change.
    pub stamp: Time,
    /// Fully qualified name of the node (`/otm_sim`).
    pub node: String,
    /// Parameters declared.
    pub new_parameters: Vec<Parameter>,
    /// Parameters changed.
    pub changed_parameters: Vec<Parameter>,
    /// Parameters undeclared.
    pub deleted_parameters: Vec<Parameter>,
}

/// Level constants of `rcl_interfaces/msg/Log`.
pub mod log_level {
    /// `DEBUG`.
    pub const DEBUG: u8 = 10;
    /// `INFO`.
    pub const INFO: u8 = 20;
    /// `WARN`.
    pub const WARN: u8 = 30;
    /// `ERROR`.
    pub const ERROR: u8 = 40;
    /// `FATAL`.
    pub const FATAL: u8 = 50;
}

/// `rcl_interfaces/msg/Log`, published on `/rosout`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct Log {
    /// Time of the log line.
    pub stamp: Time,
    /// One of the `log_level::*` constants.
    pub level: u8,
    /// Logger name.
    pub name: String,
    /// The text.
    pub msg: String,
    /// Source file.
    pub file: String,
    /// Function.
    pub function: String,
    /// Source line.
    pub line: u32,
}

/// `otm_msgs/msg/SolverStatus`, published on `~/status`: the solver's last step report.
/// Definition and units: `msg/msg/SolverStatus.msg`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
#[allow(missing_docs)]
pub struct SolverStatus {
    /// Stamp: simulation time of the report.
    pub header: Header,
    /// \[s\]
    pub sim_time: f64,
    pub step: u64,
    /// \[s\]
    pub dt: f64,
    /// \[s\]
    pub dt_limit_diffusive: f64,
    /// \[s\]
    pub dt_limit_advective: f64,
    /// \[s\]
    pub dt_limit_displacement: f64,
    /// \[s\]
    pub dt_limit_wall: f64,
    /// `solver::DtLimit::as_str`
    pub dt_limited_by: String,
    pub substeps: u32,
    /// [m^2/s]
    pub kappa: f64,
    pub node_count: u64,
    pub point_count: u64,
    /// \[kg\]
    pub total_mass: f64,
    /// \[kg\]
    pub mass_injected: f64,
    /// \[kg\]
    pub mass_removed: f64,
    /// \[kg\]
    pub mass_decayed: f64,
    /// |M0 + injected - removed - decayed - M| / (M0 + injected) \[1\]
    pub mass_drift: f64,
    /// [kg/m^D]
    pub mean_density: f64,
    /// [m^D]
    pub occupied_volume: f64,
    /// \[m\]
    pub max_node_radius: f64,
    /// [kg m^2]
    pub second_moment: f64,
    pub min_det_f: f64,
    pub newton_iterations_max: u32,
    pub newton_fallbacks: u64,
    pub neighbourhood_growths: u64,
    pub failed_solves: u32,
    pub rebuilds: u64,
    pub rejected_steps: u64,
    pub under_resolved: bool,
    pub spill_ratio: f64,
    pub spill_measured: f64,
    pub nodes_projected: u64,
    pub points_projected: u64,
    /// \[s\]
    pub step_wall_time: f64,
    pub real_time_factor: f64,
    /// \[Hz\]
    pub tick_rate: f64,
    pub short_ticks: u64,
    pub late_ticks: u64,
    pub paused: bool,
    pub accuracy: String,
}
