//! ROS 2 parameter values and parameter files in the ROS 2 YAML layout.
//!
//! A parameter file maps node names to `ros__parameters` (as `rcl_yaml_param_parser` reads it):
//!
//! ```yaml
//! /**:                       # every node
//!   ros__parameters:
//!     frame_id: world
//! otm_sim:                   # the node `otm_sim` in the root namespace (also `/otm_sim`)
//!   ros__parameters:
//!     kappa: 0.01            # 0.01 is a double, 1 would be an integer, "1" a string
//!     advection:
//!       type: rigid          # nested keys become dotted names: `advection.type`
//!       angular_velocity: [0.0, 0.0, 4.0]
//! ```
//!
//! Node keys may be nested namespaces (`ns: { otm_sim: { ros__parameters: ... } }` is `/ns/otm_sim`)
//! and may use the wildcards `*` (one name segment) and `**` (any number of segments). Entries whose
//! pattern has a wildcard are applied first, exact names after them, each group in file order, so
//! that a node-specific value wins over a `/**` value (as in rclcpp).
//!
//! Scalars are typed as ROS 2 types them: `1` is an integer, `1.0` a double, `true`/`yes`/`on` a
//! boolean, anything else (or anything quoted) a string; a sequence is an array of one element type.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};

/// A typed ROS 2 parameter value (the `rcl_interfaces/msg/ParameterValue` types, without the
/// byte array, which YAML cannot express unambiguously).
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// `bool`.
    Bool(bool),
    /// `int64`.
    Integer(i64),
    /// `float64`.
    Double(f64),
    /// `string`.
    String(String),
    /// `bool[]`.
    BoolArray(Vec<bool>),
    /// `int64[]`.
    IntegerArray(Vec<i64>),
    /// `float64[]`.
    DoubleArray(Vec<f64>),
    /// `string[]`.
    StringArray(Vec<String>),
}

impl ParamValue {
    /// The ROS 2 type name, as `ros2 param describe` prints it.
    pub fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "bool",
            ParamValue::Integer(_) => "integer",
            ParamValue::Double(_) => "double",
            ParamValue::String(_) => "string",
            ParamValue::BoolArray(_) => "bool array",
            ParamValue::IntegerArray(_) => "integer array",
            ParamValue::DoubleArray(_) => "double array",
            ParamValue::StringArray(_) => "string array",
        }
    }
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Bool(v) => write!(f, "{v}"),
            ParamValue::Integer(v) => write!(f, "{v}"),
            ParamValue::Double(v) => write!(f, "{v:?}"),
            ParamValue::String(v) => write!(f, "'{v}'"),
            ParamValue::BoolArray(v) => write!(f, "{v:?}"),
            ParamValue::IntegerArray(v) => write!(f, "{v:?}"),
            ParamValue::DoubleArray(v) => write!(f, "{v:?}"),
            ParamValue::StringArray(v) => write!(f, "{v:?}"),
        }
    }
}

/// A named parameter value from a file or from `-p name:=value`.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamOverride {
    /// Dotted parameter name, e.g. `advection.angular_velocity`.
    pub name: String,
    /// The typed value.
    pub value: ParamValue,
}

/// Errors reading parameter files or `-p` values. Each names the file (or the argument) and the key.
#[derive(Debug, thiserror::Error)]
pub enum ParamsFileError {
    /// The file could not be read.
    #[error("parameter file {path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid YAML.
    #[error("parameter file {path}: invalid YAML: {message}")]
    Yaml {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// The file's structure is not the ROS 2 layout.
    #[error("parameter file {path}: key '{key}': {problem}")]
    Layout {
        /// The file.
        path: PathBuf,
        /// The key path (node pattern and parameter name) where the problem is.
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// A `-p name:=value` argument whose value is not a parameter value.
    #[error("parameter argument '{argument}': {problem}")]
    Argument {
        /// The argument as given.
        argument: String,
        /// What is wrong.
        problem: String,
    },
}

/// A YAML document tree as far as parameter files need it (mapping order kept).
#[derive(Debug, Clone, PartialEq)]
enum Yaml {
    Null,
    Bool(bool),
    Integer(i64),
    Double(f64),
    String(String),
    Seq(Vec<Yaml>),
    Map(Vec<(String, Yaml)>),
}

impl<'de> Deserialize<'de> for Yaml {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct YamlVisitor;
        impl<'de> Visitor<'de> for YamlVisitor {
            type Value = Yaml;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a YAML value")
            }
            fn visit_unit<E>(self) -> Result<Yaml, E> {
                Ok(Yaml::Null)
            }
            fn visit_none<E>(self) -> Result<Yaml, E> {
                Ok(Yaml::Null)
            }
            fn visit_bool<E>(self, v: bool) -> Result<Yaml, E> {
                Ok(Yaml::Bool(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Yaml, E> {
                Ok(Yaml::Integer(v))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Yaml, E> {
                i64::try_from(v)
                    .map(Yaml::Integer)
                    .map_err(|_| E::custom(format!("integer {v} does not fit in int64")))
            }
            fn visit_i128<E: de::Error>(self, v: i128) -> Result<Yaml, E> {
                i64::try_from(v)
                    .map(Yaml::Integer)
                    .map_err(|_| E::custom(format!("integer {v} does not fit in int64")))
            }
            fn visit_u128<E: de::Error>(self, v: u128) -> Result<Yaml, E> {
                i64::try_from(v)
                    .map(Yaml::Integer)
                    .map_err(|_| E::custom(format!("integer {v} does not fit in int64")))
            }
            fn visit_f64<E>(self, v: f64) -> Result<Yaml, E> {
                Ok(Yaml::Double(v))
            }
            fn visit_str<E>(self, v: &str) -> Result<Yaml, E> {
                Ok(Yaml::String(v.to_owned()))
            }
            fn visit_string<E>(self, v: String) -> Result<Yaml, E> {
                Ok(Yaml::String(v))
            }
            fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Yaml, D::Error> {
                Yaml::deserialize(d)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Yaml, A::Error> {
                let mut items = Vec::new();
                while let Some(item) = seq.next_element::<Yaml>()? {
                    items.push(item);
                }
                Ok(Yaml::Seq(items))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Yaml, A::Error> {
                let mut entries = Vec::new();
                while let Some((k, v)) = map.next_entry::<Yaml, Yaml>()? {
                    let key = match k {
                        Yaml::String(s) => s,
                        Yaml::Integer(i) => i.to_string(),
                        Yaml::Bool(b) => b.to_string(),
                        Yaml::Double(d) => d.to_string(),
                        other => {
                            return Err(de::Error::custom(format!(
                                "mapping key must be a scalar, found {other:?}"
                            )));
                        }
                    };
                    entries.push((key, v));
                }
                Ok(Yaml::Map(entries))
            }
        }
        deserializer.deserialize_any(YamlVisitor)
    }
}

/// Converts a YAML node to a parameter value; `Err` carries the problem.
fn to_param(node: &Yaml) -> Result<ParamValue, String> {
    match node {
        Yaml::Null => Err("a null value is not a parameter value".into()),
        Yaml::Bool(b) => Ok(ParamValue::Bool(*b)),
        Yaml::Integer(i) => Ok(ParamValue::Integer(*i)),
        Yaml::Double(d) => Ok(ParamValue::Double(*d)),
        Yaml::String(s) => Ok(ParamValue::String(s.clone())),
        Yaml::Map(_) => Err("a mapping is not a parameter value".into()),
        Yaml::Seq(items) => {
            let first = items
                .first()
                .ok_or("an empty sequence has no element type (ROS 2 cannot type it)")?;
            macro_rules! all {
                ($variant:ident, $arr:ident) => {{
                    let mut out = Vec::with_capacity(items.len());
                    for (i, item) in items.iter().enumerate() {
                        match item {
                            Yaml::$variant(v) => out.push(v.clone()),
                            other => {
                                return Err(format!(
                                    "array elements must all have one type: element 0 is {}, element {i} is {}",
                                    kind(first),
                                    kind(other)
                                ));
                            }
                        }
                    }
                    Ok(ParamValue::$arr(out))
                }};
            }
            match first {
                Yaml::Bool(_) => all!(Bool, BoolArray),
                Yaml::Integer(_) => all!(Integer, IntegerArray),
                Yaml::Double(_) => all!(Double, DoubleArray),
                Yaml::String(_) => all!(String, StringArray),
                other => Err(format!(
                    "arrays of {} are not parameter values",
                    kind(other)
                )),
            }
        }
    }
}

fn kind(node: &Yaml) -> &'static str {
    match node {
        Yaml::Null => "null",
        Yaml::Bool(_) => "bool",
        Yaml::Integer(_) => "integer",
        Yaml::Double(_) => "double",
        Yaml::String(_) => "string",
        Yaml::Seq(_) => "sequence",
        Yaml::Map(_) => "mapping",
    }
}

/// Parses the value of `-p name:=value` as ROS 2 does (one YAML scalar or flow sequence).
pub fn parse_value(text: &str) -> Result<ParamValue, String> {
    // An empty value is an empty string in ROS 2 (`-p frame_id:=`).
    if text.trim().is_empty() {
        return Ok(ParamValue::String(String::new()));
    }
    let node: Yaml = serde_saphyr::from_str(text).map_err(|e| e.to_string())?;
    to_param(&node)
}

/// Parses one `name:=value` override (the argument of `-p`).
pub fn parse_override(argument: &str) -> Result<ParamOverride, ParamsFileError> {
    let err = |problem: String| ParamsFileError::Argument {
        argument: argument.to_owned(),
        problem,
    };
    let (name, value) = argument
        .split_once(":=")
        .ok_or_else(|| err("expected NAME:=VALUE".into()))?;
    // `-p node_name:param:=value` targets one node; the node filter is applied by the caller.
    let name = name.trim();
    if name.is_empty() {
        return Err(err("empty parameter name".into()));
    }
    let value = parse_value(value).map_err(err)?;
    Ok(ParamOverride {
        name: name.to_owned(),
        value,
    })
}

/// One `<node pattern>: ros__parameters:` block of a file.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeParams {
    /// The node pattern, normalised to start with `/` (e.g. `/otm_sim`, `/**`, `/ns/*`).
    pub pattern: String,
    /// The parameters in file order.
    pub params: Vec<ParamOverride>,
}

/// A parsed parameter file.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamsFile {
    /// Where it came from (for messages).
    pub path: PathBuf,
    /// The node blocks in file order.
    pub nodes: Vec<NodeParams>,
}

impl ParamsFile {
    /// Reads and parses a parameter file named on the command line (`--params-file`): also a
    /// pipe or `/dev/stdin` ([`super::scene_file::read_named`]).
    pub fn load_named(path: &Path) -> Result<Self, ParamsFileError> {
        let text = super::scene_file::read_named(path, super::scene_file::MAX_SCENE_BYTES)
            .map_err(|source| ParamsFileError::Io {
                path: path.to_owned(),
                source,
            })?;
        Self::parse(&text, path)
    }

    /// Reads and parses a parameter file: a regular file only.
    pub fn load(path: &Path) -> Result<Self, ParamsFileError> {
        // Bounded and non-blocking, as scene files (super::scene_file).
        let text = super::scene_file::read_limited(path, super::scene_file::MAX_SCENE_BYTES)
            .map_err(|source| ParamsFileError::Io {
                path: path.to_owned(),
                source,
            })?;
        Self::parse(&text, path)
    }

    /// Parses parameter-file text; `path` is used in messages only.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ParamsFileError> {
        let root: Yaml =
            serde_saphyr::from_str_with_options(text, super::scene_file::yaml_options()).map_err(
                |e| ParamsFileError::Yaml {
                    path: path.to_owned(),
                    message: super::scene_file::explain_parse_in(&e.to_string(), path),
                },
            )?;
        let mut nodes = Vec::new();
        match root {
            Yaml::Null => {}
            Yaml::Map(entries) => {
                for (key, value) in &entries {
                    walk_nodes(path, &[key.as_str()], value, &mut nodes)?;
                }
            }
            other => {
                return Err(ParamsFileError::Layout {
                    path: path.to_owned(),
                    key: String::new(),
                    problem: format!(
                        "the top level must map node names to ros__parameters, found a {}",
                        kind(&other)
                    ),
                });
            }
        }
        Ok(Self {
            path: path.to_owned(),
            nodes,
        })
    }

    /// The parameters that apply to the node with fully qualified name `node_fqn` (e.g.
    /// `/otm_sim`, `/ns/otm_sim`): wildcard blocks first, then exact blocks, each in file order,
    /// so that later entries override earlier ones when applied in sequence.
    pub fn params_for(&self, node_fqn: &str) -> Vec<ParamOverride> {
        let mut wild = Vec::new();
        let mut exact = Vec::new();
        for block in &self.nodes {
            if !pattern_matches(&block.pattern, node_fqn) {
                continue;
            }
            if block.pattern.contains('*') {
                wild.extend(block.params.iter().cloned());
            } else {
                exact.extend(block.params.iter().cloned());
            }
        }
        wild.extend(exact);
        wild
    }
}

fn walk_nodes(
    path: &Path,
    node_path: &[&str],
    value: &Yaml,
    out: &mut Vec<NodeParams>,
) -> Result<(), ParamsFileError> {
    let layout = |key: String, problem: String| ParamsFileError::Layout {
        path: path.to_owned(),
        key,
        problem,
    };
    let joined = node_path.join("/");
    let Yaml::Map(entries) = value else {
        return Err(layout(
            joined,
            format!(
                "expected a mapping with 'ros__parameters' under a node name, found a {}",
                kind(value)
            ),
        ));
    };
    for (key, child) in entries {
        if key == "ros__parameters" {
            let pattern = normalise_pattern(&joined);
            let mut params = Vec::new();
            match child {
                Yaml::Map(p) => {
                    for (name, v) in p {
                        flatten(path, &pattern, name, v, &mut params)?;
                    }
                }
                Yaml::Null => {}
                other => {
                    return Err(layout(
                        format!("{joined}.ros__parameters"),
                        format!("expected a mapping of parameters, found a {}", kind(other)),
                    ));
                }
            }
            out.push(NodeParams { pattern, params });
        } else {
            let mut deeper = node_path.to_vec();
            deeper.push(key);
            walk_nodes(path, &deeper, child, out)?;
        }
    }
    Ok(())
}

fn flatten(
    path: &Path,
    pattern: &str,
    name: &str,
    value: &Yaml,
    out: &mut Vec<ParamOverride>,
) -> Result<(), ParamsFileError> {
    if let Yaml::Map(children) = value {
        for (k, v) in children {
            flatten(path, pattern, &format!("{name}.{k}"), v, out)?;
        }
        return Ok(());
    }
    let value = to_param(value).map_err(|problem| ParamsFileError::Layout {
        path: path.to_owned(),
        key: format!("{pattern}: {name}"),
        problem,
    })?;
    out.push(ParamOverride {
        name: name.to_owned(),
        value,
    });
    Ok(())
}

fn normalise_pattern(joined: &str) -> String {
    let segments: Vec<&str> = joined.split('/').filter(|s| !s.is_empty()).collect();
    format!("/{}", segments.join("/"))
}

/// Matches a node pattern (`/a/b`, `*` = one segment, `**` = any number of segments) against a
/// fully qualified node name.
pub fn pattern_matches(pattern: &str, node_fqn: &str) -> bool {
    fn go(p: &[&str], n: &[&str]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some((&"**", rest)) => (0..=n.len()).any(|k| go(rest, &n[k..])),
            Some((seg, rest)) => match n.split_first() {
                Some((name, nrest)) => (*seg == "*" || seg == name) && go(rest, nrest),
                None => false,
            },
        }
    }
    let p: Vec<&str> = pattern.split('/').filter(|s| !s.is_empty()).collect();
    let n: Vec<&str> = node_fqn.split('/').filter(|s| !s.is_empty()).collect();
    go(&p, &n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> ParamsFile {
        ParamsFile::parse(text, Path::new("test.yaml")).expect("parses")
    }

    #[test]
    fn values_are_typed_as_ros2_types_them() {
        assert_eq!(parse_value("1"), Ok(ParamValue::Integer(1)));
        assert_eq!(parse_value("1.0"), Ok(ParamValue::Double(1.0)));
        assert_eq!(parse_value("-2.5e-3"), Ok(ParamValue::Double(-2.5e-3)));
        assert_eq!(parse_value("true"), Ok(ParamValue::Bool(true)));
        assert_eq!(parse_value("world"), Ok(ParamValue::String("world".into())));
        assert_eq!(parse_value("'1'"), Ok(ParamValue::String("1".into())));
        assert_eq!(
            parse_value("[1.0, 2.0]"),
            Ok(ParamValue::DoubleArray(vec![1.0, 2.0]))
        );
        assert_eq!(
            parse_value("[1, 2]"),
            Ok(ParamValue::IntegerArray(vec![1, 2]))
        );
        assert_eq!(
            parse_value("[a, b]"),
            Ok(ParamValue::StringArray(vec!["a".into(), "b".into()]))
        );
        assert_eq!(parse_value(""), Ok(ParamValue::String(String::new())));
        let mixed = parse_value("[1, 2.0]").unwrap_err();
        assert!(mixed.contains("element 1 is double"), "{mixed}");
        assert!(parse_value("[]").is_err());
    }

    #[test]
    fn override_argument() {
        let o = parse_override("kappa:=0.01").unwrap();
        assert_eq!(o.name, "kappa");
        assert_eq!(o.value, ParamValue::Double(0.01));
        let o = parse_override("advection.angular_velocity:=[0.0, 0.0, 4.0]").unwrap();
        assert_eq!(o.value, ParamValue::DoubleArray(vec![0.0, 0.0, 4.0]));
        let e = parse_override("kappa=1").unwrap_err().to_string();
        assert!(e.contains("kappa=1") && e.contains("NAME:=VALUE"), "{e}");
    }

    #[test]
    fn file_layout_nested_keys_and_wildcards() {
        let f = parse(
            "/**:\n  ros__parameters:\n    frame_id: map\n    kappa: 0.5\n\
             otm_sim:\n  ros__parameters:\n    kappa: 0.01\n    advection:\n      type: rigid\n      \
             angular_velocity: [0.0, 0.0, 4.0]\n\
             other:\n  ros__parameters:\n    kappa: 9.0\n",
        );
        let p = f.params_for("/otm_sim");
        let names: Vec<&str> = p.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "frame_id",
                "kappa",
                "kappa",
                "advection.type",
                "advection.angular_velocity"
            ]
        );
        // The node-specific kappa comes after the wildcard one, so it wins when applied in order.
        assert_eq!(p[2].value, ParamValue::Double(0.01));
        assert_eq!(p[3].value, ParamValue::String("rigid".into()));
        // A node in a namespace matches `/**` but not the root-namespace `otm_sim` block.
        let q = f.params_for("/ns/otm_sim");
        assert_eq!(q.len(), 2);
    }

    #[test]
    fn namespaced_node_keys() {
        let f = parse(
            "ns:\n  otm_sim:\n    ros__parameters:\n      rate_hz: 10.0\n\
             /ns2/otm_sim:\n  ros__parameters:\n    rate_hz: 20.0\n\
             /*/otm_sim:\n  ros__parameters:\n    frame_id: x\n",
        );
        assert_eq!(
            f.params_for("/ns/otm_sim"),
            vec![
                ParamOverride {
                    name: "frame_id".into(),
                    value: ParamValue::String("x".into())
                },
                ParamOverride {
                    name: "rate_hz".into(),
                    value: ParamValue::Double(10.0)
                }
            ]
        );
        assert_eq!(
            f.params_for("/ns2/otm_sim")[1].value,
            ParamValue::Double(20.0)
        );
        assert!(f.params_for("/otm_sim").is_empty());
    }

    #[test]
    fn errors_name_file_and_key() {
        let e = ParamsFile::parse(
            "otm_sim:\n  ros__parameters:\n    advection:\n      center: [1, 2.5]\n",
            Path::new("conf/p.yaml"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("conf/p.yaml") && e.contains("advection.center") && e.contains("element 1"),
            "{e}"
        );
        let e = ParamsFile::parse("otm_sim: 3\n", Path::new("p.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.yaml") && e.contains("'otm_sim'"), "{e}");
        let e = ParamsFile::parse("otm_sim: [\n", Path::new("bad.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.yaml") && e.contains("invalid YAML"), "{e}");
        let e = ParamsFile::load(Path::new("/nonexistent/x.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/x.yaml"), "{e}");
    }

    #[test]
    fn patterns() {
        assert!(pattern_matches("/**", "/otm_sim"));
        assert!(pattern_matches("/**", "/a/b/otm_sim"));
        assert!(pattern_matches("/**/otm_sim", "/a/otm_sim"));
        assert!(pattern_matches("/**/otm_sim", "/otm_sim"));
        assert!(!pattern_matches("/*", "/a/otm_sim"));
        assert!(pattern_matches("/otm_sim", "/otm_sim"));
        assert!(!pattern_matches("/otm_sim", "/ns/otm_sim"));
    }
}
