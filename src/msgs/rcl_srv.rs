//! The six `rcl_interfaces` parameter services (request and response bodies) and the messages only
//! they use. Field order and types follow Jazzy's `rcl_interfaces/srv/*.srv` and `msg/*.msg`
//! exactly (CDR is positional). Bounded sequences (`T[<=1]`) are CDR sequences, as `Vec`.

use serde::{Deserialize, Serialize};

use super::types::{Parameter, ParameterValue};

/// `rcl_interfaces/msg/FloatingPointRange`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct FloatingPointRange {
    /// Lower bound (inclusive).
    pub from_value: f64,
    /// Upper bound (inclusive).
    pub to_value: f64,
    /// Step from `from_value`; 0 = continuous.
    pub step: f64,
}

/// `rcl_interfaces/msg/IntegerRange`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct IntegerRange {
    /// Lower bound (inclusive).
    pub from_value: i64,
    /// Upper bound (inclusive).
    pub to_value: i64,
    /// Step from `from_value`; 0 = any integer.
    pub step: u64,
}

/// `rcl_interfaces/msg/ParameterDescriptor`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ParameterDescriptor {
    /// Parameter name.
    pub name: String,
    /// `parameter_type::*`.
    #[serde(rename = "type")]
    pub type_: u8,
    /// What it means (with units).
    pub description: String,
    /// Constraints in words.
    pub additional_constraints: String,
    /// Settable only at start-up.
    pub read_only: bool,
    /// May change type.
    pub dynamic_typing: bool,
    /// `FloatingPointRange[<=1]`.
    pub floating_point_range: Vec<FloatingPointRange>,
    /// `IntegerRange[<=1]`.
    pub integer_range: Vec<IntegerRange>,
}

/// `rcl_interfaces/msg/SetParametersResult`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct SetParametersResult {
    /// Whether the set was applied.
    pub successful: bool,
    /// Why not (empty on success).
    pub reason: String,
}

/// `rcl_interfaces/msg/ListParametersResult`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ListParametersResult {
    /// Parameter names.
    pub names: Vec<String>,
    /// Their prefixes (the parts before the last `.`), once each.
    pub prefixes: Vec<String>,
}

/// `rcl_interfaces/srv/DescribeParameters` request.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct DescribeParametersRequest {
    /// Names to describe.
    pub names: Vec<String>,
}
/// `rcl_interfaces/srv/DescribeParameters` response.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct DescribeParametersResponse {
    /// One per requested name, in order.
    pub descriptors: Vec<ParameterDescriptor>,
}

/// `rcl_interfaces/srv/GetParameters` request.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct GetParametersRequest {
    /// Names to get.
    pub names: Vec<String>,
}
/// `rcl_interfaces/srv/GetParameters` response.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct GetParametersResponse {
    /// One per requested name, in order (`NOT_SET` for an unknown name).
    pub values: Vec<ParameterValue>,
}

/// `rcl_interfaces/srv/GetParameterTypes` request.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct GetParameterTypesRequest {
    /// Names to query.
    pub names: Vec<String>,
}
/// `rcl_interfaces/srv/GetParameterTypes` response.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct GetParameterTypesResponse {
    /// `parameter_type::*` per requested name (`NOT_SET` for an unknown name).
    pub types: Vec<u8>,
}

/// `rcl_interfaces/srv/ListParameters` request.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ListParametersRequest {
    /// Prefixes to list (empty = all).
    pub prefixes: Vec<String>,
    /// Depth below the prefixes; `DEPTH_RECURSIVE = 0` means unlimited.
    pub depth: u64,
}
/// `rcl_interfaces/srv/ListParameters` response.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ListParametersResponse {
    /// The names and prefixes.
    pub result: ListParametersResult,
}

/// `rcl_interfaces/srv/SetParameters` request.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct SetParametersRequest {
    /// Parameters to set, each on its own.
    pub parameters: Vec<Parameter>,
}
/// `rcl_interfaces/srv/SetParameters` response.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct SetParametersResponse {
    /// One per parameter, in order.
    pub results: Vec<SetParametersResult>,
}

/// `rcl_interfaces/srv/SetParametersAtomically` request.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct SetParametersAtomicallyRequest {
    /// Parameters to set, all or none.
    pub parameters: Vec<Parameter>,
}
/// `rcl_interfaces/srv/SetParametersAtomically` response.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct SetParametersAtomicallyResponse {
    /// One result for the whole set.
    pub result: SetParametersResult,
}
