//! The six `rcl_interfaces` parameter services of the node (`~/describe_parameters`,
//! `~/get_parameters`, `~/get_parameter_types`, `~/list_parameters`, `~/set_parameters`,
//! `~/set_parameters_atomically`), answering both request/reply layouts (see [`super::service`]).

use rustdds::DomainParticipant;

use super::params::{Change, ParamStore, ParamType, Range};
use super::service::{Incoming, Server, ServerStats, ServiceError};
use crate::config::params_file::ParamValue;
use crate::msgs::rcl_srv::*;
use crate::msgs::{Parameter, ParameterValue, parameter_type};

/// A domain value as `rcl_interfaces/msg/ParameterValue`.
pub fn to_wire(value: &ParamValue) -> ParameterValue {
    let mut v = ParameterValue {
        type_: ParamType::of(value) as u8,
        ..ParameterValue::default()
    };
    match value {
        ParamValue::Bool(b) => v.bool_value = *b,
        ParamValue::Integer(i) => v.integer_value = *i,
        ParamValue::Double(d) => v.double_value = *d,
        ParamValue::String(s) => v.string_value = s.clone(),
        ParamValue::BoolArray(a) => v.bool_array_value = a.clone(),
        ParamValue::IntegerArray(a) => v.integer_array_value = a.clone(),
        ParamValue::DoubleArray(a) => v.double_array_value = a.clone(),
        ParamValue::StringArray(a) => v.string_array_value = a.clone(),
    }
    v
}

/// A wire value as a domain value: `Ok(None)` is `NOT_SET`; `Err` names a type the node has no
/// parameter of (byte arrays) or an unknown type code.
pub fn from_wire(v: &ParameterValue) -> Result<Option<ParamValue>, String> {
    Ok(Some(match v.type_ {
        parameter_type::NOT_SET => return Ok(None),
        parameter_type::BOOL => ParamValue::Bool(v.bool_value),
        parameter_type::INTEGER => ParamValue::Integer(v.integer_value),
        parameter_type::DOUBLE => ParamValue::Double(v.double_value),
        parameter_type::STRING => ParamValue::String(v.string_value.clone()),
        parameter_type::BOOL_ARRAY => ParamValue::BoolArray(v.bool_array_value.clone()),
        parameter_type::INTEGER_ARRAY => ParamValue::IntegerArray(v.integer_array_value.clone()),
        parameter_type::DOUBLE_ARRAY => ParamValue::DoubleArray(v.double_array_value.clone()),
        parameter_type::STRING_ARRAY => ParamValue::StringArray(v.string_array_value.clone()),
        parameter_type::BYTE_ARRAY => return Err("byte_array".into()),
        other => return Err(format!("unknown type code {other}")),
    }))
}

/// The descriptor of a declared parameter (or an empty one, as rclcpp answers for unknown names
/// in `describe_parameters` it cannot describe).
pub fn descriptor(store: &ParamStore, name: &str) -> ParameterDescriptor {
    let Some(spec) = store.spec(name) else {
        return ParameterDescriptor {
            name: name.to_owned(),
            ..ParameterDescriptor::default()
        };
    };
    let (floating_point_range, integer_range) = match spec.range {
        Range::None => (vec![], vec![]),
        Range::Float { from, to, step } => (
            vec![FloatingPointRange {
                from_value: from,
                to_value: to,
                step,
            }],
            vec![],
        ),
        Range::Integer { from, to, step } => (
            vec![],
            vec![IntegerRange {
                from_value: from,
                to_value: to,
                step,
            }],
        ),
    };
    ParameterDescriptor {
        name: spec.name.clone(),
        type_: spec.ty as u8,
        description: spec.description.clone(),
        additional_constraints: spec.constraints(),
        read_only: spec.read_only,
        dynamic_typing: false,
        floating_point_range,
        integer_range,
    }
}

fn requested(
    store: &ParamStore,
    params: &[Parameter],
) -> Vec<(String, Result<Option<ParamValue>, String>)> {
    params
        .iter()
        .map(|p| {
            let v = from_wire(&p.value).map_err(|got| match store.spec(&p.name) {
                Some(spec) => format!(
                    "Wrong parameter type, parameter {{{}}} is of type {{{}}}, setting it to {{{got}}} is not allowed.",
                    p.name,
                    spec.ty.name()
                ),
                None => format!(
                    "parameter '{}' cannot be set because it was not declared",
                    p.name
                ),
            });
            (p.name.clone(), v)
        })
        .collect()
}

fn failed(reason: String) -> SetParametersResult {
    SetParametersResult {
        successful: false,
        reason,
    }
}

/// `SetParameters` on the store: one result per parameter.
pub fn handle_set(
    store: &mut ParamStore,
    req: &SetParametersRequest,
) -> (SetParametersResponse, Vec<Change>) {
    let mut changes = Vec::new();
    let results = requested(store, &req.parameters)
        .into_iter()
        .map(|(name, v)| match v {
            Err(reason) => failed(reason),
            Ok(v) => match store.set(&[(name, v)]).pop() {
                Some(Ok(mut c)) => {
                    changes.append(&mut c);
                    SetParametersResult {
                        successful: true,
                        reason: String::new(),
                    }
                }
                Some(Err(reason)) => failed(reason),
                None => failed("internal: no result".into()),
            },
        })
        .collect();
    (SetParametersResponse { results }, changes)
}

/// `SetParametersAtomically` on the store: all or nothing.
pub fn handle_set_atomically(
    store: &mut ParamStore,
    req: &SetParametersAtomicallyRequest,
) -> (SetParametersAtomicallyResponse, Vec<Change>) {
    let mut batch = Vec::new();
    for (name, v) in requested(store, &req.parameters) {
        match v {
            Ok(v) => batch.push((name, v)),
            Err(reason) => {
                return (
                    SetParametersAtomicallyResponse {
                        result: failed(reason),
                    },
                    vec![],
                );
            }
        }
    }
    match store.set_atomically(&batch) {
        Ok(changes) => (
            SetParametersAtomicallyResponse {
                result: SetParametersResult {
                    successful: true,
                    reason: String::new(),
                },
            },
            changes,
        ),
        Err(reason) => (
            SetParametersAtomicallyResponse {
                result: failed(reason),
            },
            vec![],
        ),
    }
}

/// The six servers.
pub struct ParamServices {
    describe: Server<DescribeParametersRequest, DescribeParametersResponse>,
    get: Server<GetParametersRequest, GetParametersResponse>,
    types: Server<GetParameterTypesRequest, GetParameterTypesResponse>,
    list: Server<ListParametersRequest, ListParametersResponse>,
    set: Server<SetParametersRequest, SetParametersResponse>,
    set_atomically: Server<SetParametersAtomicallyRequest, SetParametersAtomicallyResponse>,
}

/// Requests handled per service per poll (bounds the time one poll can take).
const MAX_PER_POLL: usize = 64;

impl ParamServices {
    /// Creates the servers for the node `node_fqn` (e.g. `/otm_sim`).
    pub fn new(
        participant: &DomainParticipant,
        publisher: &rustdds::Publisher,
        node: &mut ros2_client::Node,
        node_fqn: &str,
    ) -> Result<Self, ServiceError> {
        let name = |s: &str| format!("{node_fqn}/{s}");
        let pkg = "rcl_interfaces";
        Ok(Self {
            describe: Server::new(
                participant,
                publisher,
                node,
                &name("describe_parameters"),
                pkg,
                "DescribeParameters",
            )?,
            get: Server::new(
                participant,
                publisher,
                node,
                &name("get_parameters"),
                pkg,
                "GetParameters",
            )?,
            types: Server::new(
                participant,
                publisher,
                node,
                &name("get_parameter_types"),
                pkg,
                "GetParameterTypes",
            )?,
            list: Server::new(
                participant,
                publisher,
                node,
                &name("list_parameters"),
                pkg,
                "ListParameters",
            )?,
            set: Server::new(
                participant,
                publisher,
                node,
                &name("set_parameters"),
                pkg,
                "SetParameters",
            )?,
            set_atomically: Server::new(
                participant,
                publisher,
                node,
                &name("set_parameters_atomically"),
                pkg,
                "SetParametersAtomically",
            )?,
        })
    }

    /// Counters summed over the six servers.
    pub fn stats(&self) -> ServerStats {
        let all = [
            self.describe.stats(),
            self.get.stats(),
            self.types.stats(),
            self.list.stats(),
            self.set.stats(),
            self.set_atomically.stats(),
        ];
        all.iter().fold(ServerStats::default(), |a, s| ServerStats {
            answered: a.answered + s.answered,
            malformed: a.malformed + s.malformed,
            unmatched_replies: a.unmatched_replies + s.unmatched_replies,
        })
    }

    /// Answers what has arrived; returns the changes made (to publish and apply) and warnings
    /// to log (malformed requests dropped, parameter sets rejected, with the reason).
    pub fn poll(&mut self, store: &mut ParamStore) -> (Vec<Change>, Vec<String>) {
        let mut changes = Vec::new();
        let mut malformed = Vec::new();
        let mut rejected = Vec::new();
        macro_rules! serve {
            ($server:expr, |$req:ident| $body:expr) => {
                for _ in 0..MAX_PER_POLL {
                    match $server.take() {
                        None => break,
                        Some(Incoming::Malformed(m)) => {
                            malformed.push(format!("dropped a malformed request: {m}"))
                        }
                        Some(Incoming::Request(token, $req)) => {
                            let resp = $body;
                            $server.reply(token, &resp);
                        }
                    }
                }
                $server.flush();
            };
        }
        serve!(self.describe, |req| DescribeParametersResponse {
            descriptors: req.names.iter().map(|n| descriptor(store, n)).collect(),
        });
        serve!(self.get, |req| GetParametersResponse {
            values: req
                .names
                .iter()
                .map(|n| store.get(n).map(to_wire).unwrap_or_default())
                .collect(),
        });
        serve!(self.types, |req| GetParameterTypesResponse {
            types: req
                .names
                .iter()
                .map(|n| store
                    .spec(n)
                    .map_or(parameter_type::NOT_SET, |s| s.ty as u8))
                .collect(),
        });
        serve!(self.list, |req| {
            let (names, prefixes) = store.list(&req.prefixes, req.depth);
            ListParametersResponse {
                result: ListParametersResult { names, prefixes },
            }
        });
        serve!(self.set, |req| {
            let (resp, mut c) = handle_set(store, &req);
            changes.append(&mut c);
            for (p, r) in req.parameters.iter().zip(&resp.results) {
                if !r.successful {
                    rejected.push(format!(
                        "set_parameters: '{}' rejected: {}",
                        p.name, r.reason
                    ));
                }
            }
            resp
        });
        serve!(self.set_atomically, |req| {
            let (resp, mut c) = handle_set_atomically(store, &req);
            changes.append(&mut c);
            if !resp.result.successful {
                let names: Vec<&str> = req.parameters.iter().map(|p| p.name.as_str()).collect();
                rejected.push(format!(
                    "set_parameters_atomically: {names:?} rejected (nothing changed): {}",
                    resp.result.reason
                ));
            }
            resp
        });
        malformed.append(&mut rejected);
        (changes, malformed)
    }
}

#[cfg(test)]
mod tests {
    use super::super::params::otm_sim_specs;
    use super::*;

    fn param(name: &str, value: ParameterValue) -> Parameter {
        Parameter {
            name: name.into(),
            value,
        }
    }

    #[test]
    fn wire_round_trip() {
        for v in [
            ParamValue::Bool(true),
            ParamValue::Integer(-3),
            ParamValue::Double(0.25),
            ParamValue::String("a".into()),
            ParamValue::DoubleArray(vec![1.0, 2.0, 3.0]),
            ParamValue::StringArray(vec!["x".into()]),
        ] {
            assert_eq!(from_wire(&to_wire(&v)), Ok(Some(v)));
        }
        assert_eq!(from_wire(&ParameterValue::default()), Ok(None));
    }

    #[test]
    fn set_reports_per_parameter_and_type_mismatch() {
        let mut store = ParamStore::new(otm_sim_specs());
        let req = SetParametersRequest {
            parameters: vec![
                param("kappa", ParameterValue::double(0.01)),
                param("kappa", ParameterValue::integer(1)),
                param(
                    "advection.center",
                    ParameterValue {
                        type_: parameter_type::BYTE_ARRAY,
                        byte_array_value: vec![1, 2],
                        ..ParameterValue::default()
                    },
                ),
            ],
        };
        let (resp, changes) = handle_set(&mut store, &req);
        assert!(resp.results[0].successful);
        assert!(!resp.results[1].successful);
        assert!(
            resp.results[1].reason.contains("{double}"),
            "{:?}",
            resp.results[1]
        );
        assert!(
            resp.results[2].reason.contains("{byte_array}"),
            "{:?}",
            resp.results[2]
        );
        assert_eq!(changes.len(), 1);
        assert_eq!(store.double("kappa"), 0.01);
    }

    #[test]
    fn atomic_set_is_all_or_nothing() {
        let mut store = ParamStore::new(otm_sim_specs());
        let req = SetParametersAtomicallyRequest {
            parameters: vec![
                param("kappa", ParameterValue::double(0.5)),
                param(
                    "advection.angular_velocity",
                    ParameterValue::double_array(vec![0.0, 1.0]),
                ),
            ],
        };
        let (resp, changes) = handle_set_atomically(&mut store, &req);
        assert!(!resp.result.successful);
        assert!(
            resp.result.reason.contains("exactly 3"),
            "{:?}",
            resp.result
        );
        assert!(changes.is_empty());
        assert_eq!(store.double("kappa"), 0.0);
    }

    #[test]
    fn descriptors_carry_ranges_and_read_only() {
        let store = ParamStore::new(otm_sim_specs());
        let d = descriptor(&store, "kappa");
        assert_eq!(d.type_, parameter_type::DOUBLE);
        assert_eq!(d.floating_point_range[0].from_value, 0.0);
        assert!(d.description.contains("m^2/s"));
        assert!(descriptor(&store, "scene").read_only);
        assert_eq!(
            descriptor(&store, "publish.every_n_ticks").integer_range[0].from_value,
            1
        );
        assert_eq!(descriptor(&store, "nope").type_, parameter_type::NOT_SET);
    }
}
