//! `.msg` definitions: parsing, the MCAP `ros2msg` schema text and the RIHS01 type hash.
//!
//! - Parsing follows the ROS 2 `.msg` grammar (rosidl_adapter): one `type name [default]` or
//!   `type NAME=value` per line, `#` starts a comment, nested types are `pkg/Type` or a bare `Type`
//!   of the same package; `char` is `uint8` and `byte` is `octet` in the IDL.
//! - The schema text is what rosbag2's `LocalMessageDefinitionSource::get_full_text` writes: the
//!   root `.msg` text, then depth-first every dependency not seen yet (dependencies of one type in
//!   sorted order), each as `"\n" + "=" * 80 + "\nMSG: pkg/Type\n" + text`.
//! - The hash is RIHS01 (REP 2011) as `rosidl_generator_type_description` computes it: SHA-256 over
//!   `json.dumps({"type_description": T, "referenced_type_descriptions": [sorted by name]},
//!   separators=(", ", ": "))` where each type is `{"type_name", "fields": [{"name", "type":
//!   {"type_id", "capacity", "string_capacity", "nested_type_name"}}]}` (default values dropped).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use sha2::{Digest, Sha256};

/// A `.msg` file that could not be parsed or resolved.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DefinitionError {
    /// A line that is neither a field nor a constant.
    #[error("{type_name}: line {line}: cannot parse '{text}': {reason}")]
    Syntax {
        /// `pkg/msg/Type` of the definition.
        type_name: String,
        /// 1-based line number.
        line: usize,
        /// The offending line.
        text: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// A nested type that no known definition provides.
    #[error("{type_name}: field '{field}' refers to unknown type '{nested}'")]
    UnknownType {
        /// `pkg/msg/Type` of the definition holding the field.
        type_name: String,
        /// The field name.
        field: String,
        /// The nested type as `pkg/msg/Type`.
        nested: String,
    },
}

/// The element type of a field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BaseType {
    /// A primitive (`bool`, `byte`, `char`, `int8` ... `uint64`, `float32`, `float64`), as written.
    Primitive(String),
    /// `string` or `string<=N` (bound 0: unbounded).
    String {
        /// Maximum length, 0 if unbounded.
        bound: usize,
    },
    /// `wstring` or `wstring<=N`.
    WString {
        /// Maximum length, 0 if unbounded.
        bound: usize,
    },
    /// A nested message, as `pkg/msg/Type`.
    Nested(String),
}

/// Array-ness of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Container {
    /// A single value.
    Single,
    /// `T[N]`.
    Array(usize),
    /// `T[<=N]`.
    BoundedSequence(usize),
    /// `T[]`.
    Sequence,
}

/// One field of a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// Field name.
    pub name: String,
    /// Element type.
    pub base: BaseType,
    /// Array-ness.
    pub container: Container,
    /// The nested type as written in the `.msg` (`std_msgs/Header`, `KeyValue`), for the schema's
    /// dependency list.
    pub written_type: String,
}

/// One constant of a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Constant {
    /// Primitive type as written.
    pub type_name: String,
    /// Constant name.
    pub name: String,
    /// Value as written.
    pub value: String,
}

/// A parsed `.msg` file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageDefinition {
    /// `pkg/msg/Type`.
    pub type_name: String,
    /// Fields in declaration order.
    pub fields: Vec<Field>,
    /// Constants in declaration order.
    pub constants: Vec<Constant>,
}

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64",
];

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

impl MessageDefinition {
    /// Parses the `.msg` text of `type_name` (`pkg/msg/Type`).
    pub fn parse(type_name: &str, text: &str) -> Result<Self, DefinitionError> {
        let package = type_name.split('/').next().unwrap_or_default();
        let mut fields = Vec::new();
        let mut constants = Vec::new();
        for (index, raw) in text.lines().enumerate() {
            let syntax = |reason| DefinitionError::Syntax {
                type_name: type_name.to_owned(),
                line: index + 1,
                text: raw.to_owned(),
                reason,
            };
            // String constants may contain '#'; no definition here has one, so strip comments.
            let line = raw.split('#').next().unwrap_or_default().trim();
            if line.is_empty() {
                continue;
            }
            let (type_text, rest) = line
                .split_once(char::is_whitespace)
                .ok_or_else(|| syntax("expected 'type name'"))?;
            let rest = rest.trim();
            if let Some((name, value)) = rest.split_once('=') {
                let name = name.trim();
                if !is_identifier(name) {
                    return Err(syntax("bad constant name"));
                }
                constants.push(Constant {
                    type_name: type_text.to_owned(),
                    name: name.to_owned(),
                    value: value.trim().to_owned(),
                });
                continue;
            }
            let name = rest.split_whitespace().next().unwrap_or_default();
            if !is_identifier(name) {
                return Err(syntax("bad field name"));
            }
            let (element, container) = match type_text.split_once('[') {
                None => (type_text, Container::Single),
                Some((element, bracket)) => {
                    let inner = bracket
                        .strip_suffix(']')
                        .ok_or_else(|| syntax("unclosed '['"))?;
                    let container = if inner.is_empty() {
                        Container::Sequence
                    } else if let Some(bound) = inner.strip_prefix("<=") {
                        Container::BoundedSequence(
                            bound.parse().map_err(|_| syntax("bad sequence bound"))?,
                        )
                    } else {
                        Container::Array(inner.parse().map_err(|_| syntax("bad array size"))?)
                    };
                    (element, container)
                }
            };
            let string_bound = |prefix: &str| -> Result<Option<usize>, DefinitionError> {
                match element.strip_prefix(prefix) {
                    Some("") => Ok(Some(0)),
                    Some(bound) => match bound.strip_prefix("<=") {
                        Some(n) => n.parse().map(Some).map_err(|_| syntax("bad string bound")),
                        None => Ok(None),
                    },
                    None => Ok(None),
                }
            };
            let base = if PRIMITIVES.contains(&element) {
                BaseType::Primitive(element.to_owned())
            } else if let Some(bound) = string_bound("wstring")? {
                BaseType::WString { bound }
            } else if let Some(bound) = string_bound("string")? {
                BaseType::String { bound }
            } else {
                let parts: Vec<&str> = element.split('/').collect();
                let full = match parts.as_slice() {
                    [t] if is_identifier(t) => format!("{package}/msg/{t}"),
                    [p, t] if is_identifier(p) && is_identifier(t) => format!("{p}/msg/{t}"),
                    [p, "msg", t] if is_identifier(p) && is_identifier(t) => {
                        format!("{p}/msg/{t}")
                    }
                    _ => return Err(syntax("unknown field type")),
                };
                BaseType::Nested(full)
            };
            fields.push(Field {
                name: name.to_owned(),
                base,
                container,
                written_type: element.to_owned(),
            });
        }
        Ok(Self {
            type_name: type_name.to_owned(),
            fields,
            constants,
        })
    }

    /// The nested types of the fields as `pkg/msg/Type`, in field order, with repeats.
    pub fn nested_types(&self) -> impl Iterator<Item = &str> {
        self.fields.iter().filter_map(|f| match &f.base {
            BaseType::Nested(n) => Some(n.as_str()),
            _ => None,
        })
    }
}

/// A set of `.msg` texts by `pkg/msg/Type`, from which full schema texts and hashes are built.
#[derive(Debug, Clone, Default)]
pub struct Library {
    texts: BTreeMap<String, &'static str>,
    parsed: BTreeMap<String, MessageDefinition>,
}

impl Library {
    /// Builds a library from `(pkg/msg/Type, .msg text)` pairs.
    pub fn new(
        definitions: impl IntoIterator<Item = (&'static str, &'static str)>,
    ) -> Result<Self, DefinitionError> {
        let mut library = Self::default();
        for (name, text) in definitions {
            library
                .parsed
                .insert(name.to_owned(), MessageDefinition::parse(name, text)?);
            library.texts.insert(name.to_owned(), text);
        }
        for def in library.parsed.values() {
            for field in &def.fields {
                if let BaseType::Nested(n) = &field.base
                    && !library.parsed.contains_key(n)
                {
                    return Err(DefinitionError::UnknownType {
                        type_name: def.type_name.clone(),
                        field: field.name.clone(),
                        nested: n.clone(),
                    });
                }
            }
        }
        Ok(library)
    }

    /// The parsed definition of `pkg/msg/Type`.
    pub fn get(&self, type_name: &str) -> Option<&MessageDefinition> {
        self.parsed.get(type_name)
    }

    /// The `.msg` text of `pkg/msg/Type`.
    pub fn text(&self, type_name: &str) -> Option<&'static str> {
        self.texts.get(type_name).copied()
    }

    /// The MCAP `ros2msg` schema data for `pkg/msg/Type`, as rosbag2 writes it.
    pub fn schema_text(&self, type_name: &str) -> Option<String> {
        let mut seen = BTreeSet::new();
        let mut out = String::new();
        self.append_schema(type_name, &mut seen, &mut out)?;
        Some(out)
    }

    fn append_schema(
        &self,
        type_name: &str,
        seen: &mut BTreeSet<String>,
        out: &mut String,
    ) -> Option<()> {
        let def = self.parsed.get(type_name)?;
        out.push_str(self.texts.get(type_name)?);
        let package = type_name.split('/').next().unwrap_or_default();
        // rosbag2 names a dependency as written (`pkg/Type`, a bare `Type` gets the package
        // prefix) and visits them in std::set order.
        let deps: BTreeSet<(String, String)> = def
            .fields
            .iter()
            .filter_map(|f| match &f.base {
                BaseType::Nested(full) => {
                    let written = if f.written_type.contains('/') {
                        f.written_type.clone()
                    } else {
                        format!("{package}/{}", f.written_type)
                    };
                    Some((written, full.clone()))
                }
                _ => None,
            })
            .collect();
        for (written, full) in deps {
            if seen.insert(written.clone()) {
                out.push('\n');
                out.push_str(&"=".repeat(80));
                out.push_str("\nMSG: ");
                out.push_str(&written);
                out.push('\n');
                self.append_schema(&full, seen, out)?;
            }
        }
        Some(())
    }

    /// The canonical JSON that RIHS01 hashes, for `pkg/msg/Type`.
    pub fn hashable_json(&self, type_name: &str) -> Option<String> {
        let root = self.parsed.get(type_name)?;
        let mut referenced = BTreeSet::new();
        let mut queue: Vec<String> = root.nested_types().map(str::to_owned).collect();
        while let Some(t) = queue.pop() {
            if referenced.insert(t.clone()) {
                queue.extend(self.parsed.get(&t)?.nested_types().map(str::to_owned));
            }
        }
        let mut json = String::from("{\"type_description\": ");
        write_individual(root, &mut json);
        json.push_str(", \"referenced_type_descriptions\": [");
        for (i, t) in referenced.iter().enumerate() {
            if i > 0 {
                json.push_str(", ");
            }
            write_individual(self.parsed.get(t)?, &mut json);
        }
        json.push_str("]}");
        Some(json)
    }

    /// The RIHS01 type hash of `pkg/msg/Type` (`RIHS01_` + 64 hex digits).
    pub fn type_hash(&self, type_name: &str) -> Option<String> {
        let json = self.hashable_json(type_name)?;
        let digest = Sha256::digest(json.as_bytes());
        let mut out = String::from("RIHS01_");
        for b in digest {
            let _ = write!(out, "{b:02x}");
        }
        Some(out)
    }
}

/// Type ids of `type_description_interfaces/msg/FieldType`.
fn value_type_id(base: &BaseType) -> u8 {
    match base {
        BaseType::Nested(_) => 1,
        BaseType::Primitive(p) => match p.as_str() {
            "int8" => 2,
            // `char` is uint8 in the IDL that rosidl_adapter generates from a .msg.
            "uint8" | "char" => 3,
            "int16" => 4,
            "uint16" => 5,
            "int32" => 6,
            "uint32" => 7,
            "int64" => 8,
            "uint64" => 9,
            "float32" => 10,
            "float64" => 11,
            "bool" => 15,
            // `byte` is `octet`.
            "byte" => 16,
            other => unreachable!("primitive {other} not in PRIMITIVES"),
        },
        BaseType::String { bound: 0 } => 17,
        BaseType::WString { bound: 0 } => 18,
        BaseType::String { .. } => 21,
        BaseType::WString { .. } => 22,
    }
}

fn write_individual(def: &MessageDefinition, json: &mut String) {
    let _ = write!(
        json,
        "{{\"type_name\": {}, \"fields\": [",
        json_string(&def.type_name)
    );
    // rosidl_adapter gives an empty message one dummy member.
    let dummy = [Field {
        name: "structure_needs_at_least_one_member".into(),
        base: BaseType::Primitive("uint8".into()),
        container: Container::Single,
        written_type: "uint8".into(),
    }];
    let fields = if def.fields.is_empty() {
        &dummy[..]
    } else {
        &def.fields[..]
    };
    for (i, f) in fields.iter().enumerate() {
        if i > 0 {
            json.push_str(", ");
        }
        let (offset, capacity) = match f.container {
            Container::Single => (0, 0),
            Container::Array(n) => (48, n),
            // rosidl reports no capacity for bounded sequences (field_type_capacity).
            Container::BoundedSequence(_) => (96, 0),
            Container::Sequence => (144, 0),
        };
        let string_capacity = match f.base {
            BaseType::String { bound } | BaseType::WString { bound } => bound,
            _ => 0,
        };
        let nested = match &f.base {
            BaseType::Nested(n) => n.as_str(),
            _ => "",
        };
        let _ = write!(
            json,
            "{{\"name\": {}, \"type\": {{\"type_id\": {}, \"capacity\": {capacity}, \
             \"string_capacity\": {string_capacity}, \"nested_type_name\": {}}}}}",
            json_string(&f.name),
            u32::from(value_type_id(&f.base)) + offset,
            json_string(nested)
        );
    }
    json.push_str("]}");
}

/// A JSON string literal as Python's `json.dumps(ensure_ascii=True)` writes it.
fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 || (c as u32) > 0x7e => {
                let mut buf = [0u16; 2];
                for unit in c.encode_utf16(&mut buf) {
                    let _ = write!(out, "\\u{unit:04x}");
                }
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}
