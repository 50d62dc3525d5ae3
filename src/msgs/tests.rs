//! Checks of the message types against their definitions and against Jazzy's published hashes.

use std::cell::RefCell;
use std::collections::BTreeMap;

use serde::Serialize;
use serde::ser::{self, Impossible};

use super::definition::{BaseType, Container, MessageDefinition};
use super::*;

/// RIHS01 hashes as ROS 2 Jazzy computes them. Sources: the `*__EXPECTED_HASH` tables that Jazzy's
/// rosidl_generator_c writes into every generated `*__description.c` (found in public colcon build
/// trees) for Time, Header, PointCloud2, DiagnosticStatus, and the Jazzy type store of rosbags
/// 0.11.9 (`get_typestore(Stores.ROS2_JAZZY).hash_rihs01`, generated from the Jazzy interfaces),
/// which agrees with those four, for the rest.
const JAZZY_HASHES: &[(&str, &str)] = &[
    (
        "builtin_interfaces/msg/Time",
        "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
    ),
    (
        "std_msgs/msg/Header",
        "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    ),
    (
        "sensor_msgs/msg/PointField",
        "RIHS01_5c6a4750728c2bcfbbf7037225b20b02d4429634732146b742dee1726637ef01",
    ),
    (
        "sensor_msgs/msg/PointCloud2",
        "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
    ),
    (
        "diagnostic_msgs/msg/KeyValue",
        "RIHS01_d68081eaa540288c5440753baecef0c4e16e81a5f78ad68902ded5100413bb42",
    ),
    (
        "diagnostic_msgs/msg/DiagnosticStatus",
        "RIHS01_b0e3e692ea2d54a8af2f4ef1930e81556a2db55216b771f8a7d2724ed47bf0e4",
    ),
    (
        "diagnostic_msgs/msg/DiagnosticArray",
        "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
    ),
    (
        "rosgraph_msgs/msg/Clock",
        "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
    ),
    (
        "rcl_interfaces/msg/ParameterType",
        "RIHS01_df29ed057a834862187be24dd187d981790ff3ea6502f4cd27b432cbc42c6d46",
    ),
    (
        "rcl_interfaces/msg/ParameterValue",
        "RIHS01_115fc089a387e23c7ecd3525c9189c379109119d6ab82e8dfbde0fdf6a7f9b68",
    ),
    (
        "rcl_interfaces/msg/Parameter",
        "RIHS01_ddfe6442cffc462317adb5c92536a7b6dd55858c5c3e1e328165a6b73c2831af",
    ),
    (
        "rcl_interfaces/msg/ParameterEvent",
        "RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204",
    ),
    (
        "rcl_interfaces/msg/Log",
        "RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac",
    ),
];

#[test]
fn hashes_match_jazzy() {
    let lib = definitions();
    for (name, want) in JAZZY_HASHES {
        assert_eq!(lib.type_hash(name).as_deref(), Some(*want), "{name}");
    }
    assert_eq!(PointCloud2::type_hash(), JAZZY_HASHES[3].1);
    // Ours: well-formed and distinct from everything else.
    let ours = SolverStatus::type_hash();
    assert!(
        ours.starts_with("RIHS01_") && ours.len() == 7 + 64,
        "{ours}"
    );
    assert!(JAZZY_HASHES.iter().all(|(_, h)| *h != ours));
}

#[test]
fn hashable_json_layout() {
    // The exact layout rosidl_generator_type_description hashes (json.dumps, ", " / ": ").
    let json = definitions()
        .hashable_json("rosgraph_msgs/msg/Clock")
        .unwrap();
    assert_eq!(
        json,
        "{\"type_description\": {\"type_name\": \"rosgraph_msgs/msg/Clock\", \"fields\": \
         [{\"name\": \"clock\", \"type\": {\"type_id\": 1, \"capacity\": 0, \"string_capacity\": \
         0, \"nested_type_name\": \"builtin_interfaces/msg/Time\"}}]}, \
         \"referenced_type_descriptions\": [{\"type_name\": \"builtin_interfaces/msg/Time\", \
         \"fields\": [{\"name\": \"sec\", \"type\": {\"type_id\": 6, \"capacity\": 0, \
         \"string_capacity\": 0, \"nested_type_name\": \"\"}}, {\"name\": \"nanosec\", \"type\": \
         {\"type_id\": 7, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \
         \"\"}}]}]}"
    );
}

#[test]
fn bounded_and_array_types_follow_rosidl() {
    let def = MessageDefinition::parse(
        "p/msg/T",
        "string<=5 a\nint32[3] b\nfloat64[<=4] c\nT2[] d\nchar e\nbyte f\nint8 K=1 # const\n",
    )
    .unwrap();
    assert_eq!(def.fields.len(), 6);
    assert_eq!(def.constants.len(), 1);
    assert_eq!(def.fields[0].base, BaseType::String { bound: 5 });
    assert_eq!(def.fields[1].container, Container::Array(3));
    assert_eq!(def.fields[2].container, Container::BoundedSequence(4));
    assert_eq!(def.fields[3].base, BaseType::Nested("p/msg/T2".into()));
    assert!(MessageDefinition::parse("p/msg/T", "int32\n").is_err());
    assert!(MessageDefinition::parse("p/msg/T", "int32[x] a\n").is_err());
}

#[test]
fn schema_text_is_rosbag2_layout() {
    let sep = "=".repeat(80);
    let want = format!(
        "{}\n{sep}\nMSG: sensor_msgs/PointField\n{}\n{sep}\nMSG: std_msgs/Header\n{}\n{sep}\n\
         MSG: builtin_interfaces/Time\n{}",
        include_str!("defs/sensor_msgs/msg/PointCloud2.msg"),
        include_str!("defs/sensor_msgs/msg/PointField.msg"),
        include_str!("defs/std_msgs/msg/Header.msg"),
        include_str!("defs/builtin_interfaces/msg/Time.msg"),
    );
    assert_eq!(PointCloud2::schema_text(), want);
    // Each dependency once, even when referenced twice (ParameterEvent: Time, Parameter x3).
    let pe = ParameterEvent::schema_text();
    assert_eq!(pe.matches("MSG: rcl_interfaces/Parameter\n").count(), 1);
    assert_eq!(pe.matches("MSG: builtin_interfaces/Time\n").count(), 1);
    assert_eq!(
        pe.matches("MSG: rcl_interfaces/ParameterValue\n").count(),
        1
    );
}

#[test]
fn names() {
    assert_eq!(
        DiagnosticArray::dds_type_name(),
        "diagnostic_msgs::msg::dds_::DiagnosticArray_"
    );
    assert_eq!(SolverStatus::package(), "otm_msgs");
    assert_eq!(SolverStatus::type_name(), "SolverStatus");
    assert!(SolverStatus::definition().contains("float64 real_time_factor"));
}

#[test]
fn cdr_bytes_are_xcdr1_le() {
    let h = Header {
        stamp: Time { sec: 1, nanosec: 2 },
        frame_id: "ab".into(),
    };
    assert_eq!(
        h.to_cdr().unwrap(),
        [
            0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0
        ]
    );
    // Alignment is relative to the body: a u8 then an i64 pads to offset 8 of the body.
    let v = ParameterValue::integer(-2);
    let bytes = v.to_cdr().unwrap();
    assert_eq!(&bytes[4..6], &[parameter_type::INTEGER, 0]);
    assert_eq!(&bytes[12..20], &(-2i64).to_le_bytes());
    assert_eq!(ParameterValue::from_cdr(&bytes).unwrap(), v);
    assert!(ParameterValue::from_cdr(&bytes[..3]).is_err());
}

#[test]
fn cloud_from_columns() {
    let x = [1.0, -2.5, 3.25];
    let d = [0.5, f64::NAN, 7.0];
    let c = PointCloud2::from_columns(Header::default(), &[("x", &x), ("density", &d)]).unwrap();
    assert_eq!((c.height, c.width, c.point_step, c.row_step), (1, 3, 8, 24));
    assert!(!c.is_dense && !c.is_bigendian);
    assert_eq!(c.fields[1].offset, 4);
    assert_eq!(c.fields[1].datatype, point_field::FLOAT32);
    assert_eq!(&c.data[8..12], &(-2.5f32).to_le_bytes());
    assert_eq!(&c.data[20..24], &7.0f32.to_le_bytes());
    let back = PointCloud2::from_cdr(&c.to_cdr().unwrap()).unwrap();
    assert_eq!(back.data, c.data);
    assert!(matches!(
        PointCloud2::from_columns(Header::default(), &[("x", &x), ("y", &x[..2])]),
        Err(CloudError::Length { .. })
    ));
}

#[test]
fn time_conversions() {
    assert_eq!(
        Time::from_seconds(-1.7),
        Time {
            sec: -2,
            nanosec: 300_000_000
        }
    );
    assert_eq!(Time::from_nanos(1_500_000_000).as_seconds(), 1.5);
    assert_eq!(Time::from_seconds(1e300).sec, i32::MAX);
}

// ---- Struct shape versus .msg field list ---------------------------------------------------

/// A message type's name and a function recording the shape of a sample of it.
type Sample = (&'static str, Box<dyn Fn(&ShapeRecorder) -> String>);

/// Samples with one element in every sequence, so that element types show.
fn samples() -> Vec<Sample> {
    fn one<M: RosMessage>(m: M) -> Sample {
        (M::ROS_NAME, Box::new(move |r| m.serialize(r).unwrap()))
    }
    let kv = KeyValue::default();
    let pv = ParameterValue {
        byte_array_value: vec![0],
        bool_array_value: vec![false],
        integer_array_value: vec![0],
        double_array_value: vec![0.0],
        string_array_value: vec![String::new()],
        ..ParameterValue::default()
    };
    let p = Parameter {
        name: String::new(),
        value: pv.clone(),
    };
    let status = DiagnosticStatus {
        values: vec![kv.clone()],
        ..DiagnosticStatus::default()
    };
    vec![
        one(Time::default()),
        one(Header::default()),
        one(PointField::default()),
        one(PointCloud2 {
            fields: vec![PointField::default()],
            data: vec![0],
            ..PointCloud2::default()
        }),
        one(kv),
        one(status.clone()),
        one(DiagnosticArray {
            header: Header::default(),
            status: vec![status],
        }),
        one(Clock::default()),
        one(pv),
        one(p.clone()),
        one(ParameterEvent {
            new_parameters: vec![p.clone()],
            changed_parameters: vec![p.clone()],
            deleted_parameters: vec![p],
            ..ParameterEvent::default()
        }),
        one(Log::default()),
        one(SolverStatus::default()),
    ]
}

/// What the Rust side must look like for a `.msg` field.
fn expected_kind(base: &BaseType, container: Container) -> Vec<String> {
    let element = match base {
        BaseType::Primitive(p) => match p.as_str() {
            "bool" => "bool",
            "byte" | "char" | "uint8" => "u8",
            "int8" => "i8",
            "int16" => "i16",
            "uint16" => "u16",
            "int32" => "i32",
            "uint32" => "u32",
            "int64" => "i64",
            "uint64" => "u64",
            "float32" => "f32",
            "float64" => "f64",
            other => panic!("primitive {other}"),
        }
        .to_owned(),
        BaseType::String { .. } | BaseType::WString { .. } => "string".to_owned(),
        BaseType::Nested(n) => n.rsplit('/').next().unwrap().to_owned(),
    };
    match container {
        Container::Single => vec![element],
        _ if element == "u8" => vec![format!("seq<{element}>"), "bytes".to_owned()],
        _ => vec![format!("seq<{element}>")],
    }
}

#[test]
fn structs_match_msg_field_lists() {
    let recorder = ShapeRecorder::default();
    let samples = samples();
    for (name, f) in &samples {
        let kind = f(&recorder);
        assert_eq!(kind, name.rsplit('/').next().unwrap(), "{name}");
    }
    let structs = recorder.structs.borrow();
    // Every definition with fields has a Rust struct, and each struct matches its .msg.
    for (name, _) in DEFINITIONS {
        let def = definitions().get(name).unwrap();
        if def.fields.is_empty() {
            continue; // constants only (ParameterType): a Rust module of constants
        }
        let short = name.rsplit('/').next().unwrap();
        let rust = structs
            .get(short)
            .unwrap_or_else(|| panic!("{name}: no Rust struct in samples()"));
        let want: Vec<(String, Vec<String>)> = def
            .fields
            .iter()
            .map(|f| (f.name.clone(), expected_kind(&f.base, f.container)))
            .collect();
        assert_eq!(rust.len(), want.len(), "{name}: field count");
        for ((rname, rkind), (wname, wkinds)) in rust.iter().zip(&want) {
            assert_eq!(rname, wname, "{name}: field order/name");
            assert!(
                wkinds.contains(rkind),
                "{name}.{rname}: Rust {rkind}, .msg wants {wkinds:?}"
            );
        }
    }
    assert_eq!(
        samples.len(),
        DEFINITIONS.len() - 1,
        "a sample per message type"
    );
}

/// A serde serializer that records the shape of a value: primitive kinds, `seq<T>`, `bytes`,
/// struct names, and for each struct its field names and kinds.
#[derive(Default)]
struct ShapeRecorder {
    structs: RefCell<BTreeMap<String, Vec<(String, String)>>>,
}

#[derive(Debug)]
struct ShapeError(String);
impl std::fmt::Display for ShapeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for ShapeError {}
impl ser::Error for ShapeError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Self(msg.to_string())
    }
}

macro_rules! prim {
    ($($f:ident: $t:ty => $k:literal),*) => {
        $(fn $f(self, _: $t) -> Result<String, ShapeError> { Ok($k.to_owned()) })*
    };
}

fn unsupported<T>(what: &str) -> Result<T, ShapeError> {
    Err(ShapeError(format!("{what} is not a ROS message shape")))
}

impl<'a> ser::Serializer for &'a ShapeRecorder {
    type Ok = String;
    type Error = ShapeError;
    type SerializeSeq = Seq<'a>;
    type SerializeTuple = Impossible<String, ShapeError>;
    type SerializeTupleStruct = Impossible<String, ShapeError>;
    type SerializeTupleVariant = Impossible<String, ShapeError>;
    type SerializeMap = Impossible<String, ShapeError>;
    type SerializeStruct = Struct<'a>;
    type SerializeStructVariant = Impossible<String, ShapeError>;

    prim!(serialize_bool: bool => "bool", serialize_i8: i8 => "i8", serialize_i16: i16 => "i16",
          serialize_i32: i32 => "i32", serialize_i64: i64 => "i64", serialize_u8: u8 => "u8",
          serialize_u16: u16 => "u16", serialize_u32: u32 => "u32", serialize_u64: u64 => "u64",
          serialize_f32: f32 => "f32", serialize_f64: f64 => "f64", serialize_char: char => "char",
          serialize_str: &str => "string", serialize_bytes: &[u8] => "bytes");

    fn serialize_none(self) -> Result<String, ShapeError> {
        unsupported("Option")
    }
    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<String, ShapeError> {
        unsupported("Option")
    }
    fn serialize_unit(self) -> Result<String, ShapeError> {
        unsupported("()")
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<String, ShapeError> {
        unsupported("unit struct")
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
    ) -> Result<String, ShapeError> {
        unsupported("enum")
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: &T,
    ) -> Result<String, ShapeError> {
        unsupported("newtype")
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<String, ShapeError> {
        unsupported("enum")
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Seq<'a>, ShapeError> {
        Ok(Seq {
            recorder: self,
            element: None,
        })
    }
    fn serialize_tuple(self, _: usize) -> Result<Self::SerializeTuple, ShapeError> {
        unsupported("tuple")
    }
    fn serialize_tuple_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleStruct, ShapeError> {
        unsupported("tuple struct")
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, ShapeError> {
        unsupported("enum")
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, ShapeError> {
        unsupported("map")
    }
    fn serialize_struct(self, name: &'static str, _: usize) -> Result<Struct<'a>, ShapeError> {
        Ok(Struct {
            recorder: self,
            name,
            fields: Vec::new(),
        })
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, ShapeError> {
        unsupported("enum")
    }
}

struct Seq<'a> {
    recorder: &'a ShapeRecorder,
    element: Option<String>,
}

impl ser::SerializeSeq for Seq<'_> {
    type Ok = String;
    type Error = ShapeError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), ShapeError> {
        let kind = v.serialize(self.recorder)?;
        self.element.get_or_insert(kind);
        Ok(())
    }
    fn end(self) -> Result<String, ShapeError> {
        Ok(format!("seq<{}>", self.element.as_deref().unwrap_or("?")))
    }
}

struct Struct<'a> {
    recorder: &'a ShapeRecorder,
    name: &'static str,
    fields: Vec<(String, String)>,
}

impl ser::SerializeStruct for Struct<'_> {
    type Ok = String;
    type Error = ShapeError;
    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        v: &T,
    ) -> Result<(), ShapeError> {
        let kind = v.serialize(self.recorder)?;
        self.fields.push((key.to_owned(), kind));
        Ok(())
    }
    fn end(self) -> Result<String, ShapeError> {
        self.recorder
            .structs
            .borrow_mut()
            .insert(self.name.to_owned(), self.fields);
        Ok(self.name.to_owned())
    }
}

#[test]
fn cdr_is_byte_identical_to_what_ros2_client_publishes() {
    // ros2-client's Publisher writes through rustdds's DataWriterCdr, i.e.
    // CDRSerializerAdapter<M, LittleEndian>, and sends the representation id CDR_LE in front.
    use rustdds::no_key::SerializerAdapter;
    fn check<M: RosMessage>(m: &M) {
        let ours = m.to_cdr().unwrap();
        let theirs = <rustdds::CDRSerializerAdapter<M> as SerializerAdapter<M>>::to_bytes(m)
            .unwrap_or_else(|e| panic!("{}: {e}", M::ROS_NAME));
        let header = <rustdds::CDRSerializerAdapter<M> as SerializerAdapter<M>>::output_encoding()
            .to_bytes();
        assert_eq!(&ours[..2], &header, "{}", M::ROS_NAME);
        assert_eq!(&ours[4..], &theirs[..], "{}", M::ROS_NAME);
    }
    let x = [1.0, 2.0, -3.0];
    check(
        &PointCloud2::from_columns(
            Header {
                stamp: Time::from_seconds(2.5),
                frame_id: "world".into(),
            },
            &[("x", &x), ("y", &x)],
        )
        .unwrap(),
    );
    check(&ParameterEvent {
        node: "/otm_sim".into(),
        changed_parameters: vec![Parameter {
            name: "advection.angular_velocity".into(),
            value: ParameterValue {
                byte_array_value: vec![1, 2, 3],
                ..ParameterValue::double_array(vec![0.0, 0.0, 4.0])
            },
        }],
        ..ParameterEvent::default()
    });
    check(&SolverStatus {
        accuracy: "fine".into(),
        ..SolverStatus::default()
    });
    check(&Log {
        msg: "x".into(),
        ..Log::default()
    });
    check(&DiagnosticArray {
        header: Header::default(),
        status: vec![DiagnosticStatus {
            values: vec![KeyValue::default()],
            ..DiagnosticStatus::default()
        }],
    });
    check(&Clock::default());
}

#[test]
fn any_message_dispatches_on_the_type_name() {
    let clock = Clock {
        clock: Time { sec: 3, nanosec: 4 },
    };
    let bytes = clock.to_cdr().unwrap();
    assert_eq!(
        AnyMessage::from_cdr("rosgraph_msgs/msg/Clock", &bytes).unwrap(),
        Some(AnyMessage::Clock(clock))
    );
    assert_eq!(
        AnyMessage::from_cdr("std_msgs/msg/String", &bytes).unwrap(),
        None
    );
    assert!(AnyMessage::from_cdr("otm_msgs/msg/SolverStatus", &bytes).is_err());
}
