//! ROS 2 type descriptions of the messages priostack speaks and their
//! RIHS01 hashes: the hash every generated ROS 2 type support carries and
//! rmw_zenoh puts into every key expression (docs/ROS2.md, "Key expressions
//! and type hashes", names the sources).
//!
//! RIHS01 is the SHA-256 of one JSON text: `{"type_description": T,
//! "referenced_type_descriptions": [R...]}` where T is the type's
//! description, the Rs are every type it references (transitively), sorted
//! by name, and each description is `{"type_name": ..., "fields": [{"name":
//! ..., "type": {"type_id": .., "capacity": .., "string_capacity": ..,
//! "nested_type_name": ..}}]}` (the fields' default values removed),
//! serialised by Python's `json.dumps` with separators `", "` and `": "`,
//! keys in that order, ASCII only. Checked against the hashes `rosbags`
//! computes independently and the published ones
//! (`transports/ros2/tests/rosbags.rs`).

use sha2::{Digest, Sha256};
use std::fmt::Write as _;

/// `type_description_interfaces/msg/FieldType` ids used here.
pub mod field_type {
    /// A nested message.
    pub const NESTED: u8 = 1;
    /// `uint8`.
    pub const UINT8: u8 = 3;
    /// `uint16`.
    pub const UINT16: u8 = 5;
    /// `int32`.
    pub const INT32: u8 = 6;
    /// `uint32`.
    pub const UINT32: u8 = 7;
    /// `float64`.
    pub const DOUBLE: u8 = 11;
    /// `bool`.
    pub const BOOLEAN: u8 = 15;
    /// `string`.
    pub const STRING: u8 = 17;
    /// Added to an element type for an unbounded sequence (`T[]`).
    pub const SEQUENCE: u8 = 144;
}

use field_type::*;

/// One field of a message.
#[derive(Debug)]
pub struct Field {
    /// Field name.
    pub name: &'static str,
    /// A [`field_type`] id (element id + [`SEQUENCE`] for `T[]`).
    pub type_id: u8,
    /// The nested type, for [`NESTED`] (and its sequence).
    pub nested: Option<&'static TypeDesc>,
}

/// A message type: its name and fields.
#[derive(Debug)]
pub struct TypeDesc {
    /// `package/msg/Name`.
    pub name: &'static str,
    /// Fields in declaration order.
    pub fields: &'static [Field],
}

const fn f(name: &'static str, type_id: u8) -> Field {
    Field {
        name,
        type_id,
        nested: None,
    }
}

const fn nested(name: &'static str, t: &'static TypeDesc, sequence: bool) -> Field {
    Field {
        name,
        type_id: if sequence { NESTED + SEQUENCE } else { NESTED },
        nested: Some(t),
    }
}

/// `builtin_interfaces/msg/Time`.
pub static TIME: TypeDesc = TypeDesc {
    name: "builtin_interfaces/msg/Time",
    fields: &[f("sec", INT32), f("nanosec", UINT32)],
};
/// `std_msgs/msg/Header`.
pub static HEADER: TypeDesc = TypeDesc {
    name: "std_msgs/msg/Header",
    fields: &[nested("stamp", &TIME, false), f("frame_id", STRING)],
};
/// `sensor_msgs/msg/JointState`.
pub static JOINT_STATE: TypeDesc = TypeDesc {
    name: "sensor_msgs/msg/JointState",
    fields: &[
        nested("header", &HEADER, false),
        f("name", STRING + SEQUENCE),
        f("position", DOUBLE + SEQUENCE),
        f("velocity", DOUBLE + SEQUENCE),
        f("effort", DOUBLE + SEQUENCE),
    ],
};
/// `std_msgs/msg/MultiArrayDimension`.
pub static MULTI_ARRAY_DIMENSION: TypeDesc = TypeDesc {
    name: "std_msgs/msg/MultiArrayDimension",
    fields: &[f("label", STRING), f("size", UINT32), f("stride", UINT32)],
};
/// `std_msgs/msg/MultiArrayLayout`.
pub static MULTI_ARRAY_LAYOUT: TypeDesc = TypeDesc {
    name: "std_msgs/msg/MultiArrayLayout",
    fields: &[
        nested("dim", &MULTI_ARRAY_DIMENSION, true),
        f("data_offset", UINT32),
    ],
};
/// `std_msgs/msg/Float64MultiArray`.
pub static FLOAT64_MULTI_ARRAY: TypeDesc = TypeDesc {
    name: "std_msgs/msg/Float64MultiArray",
    fields: &[
        nested("layout", &MULTI_ARRAY_LAYOUT, false),
        f("data", DOUBLE + SEQUENCE),
    ],
};
/// `std_msgs/msg/UInt16MultiArray`.
pub static UINT16_MULTI_ARRAY: TypeDesc = TypeDesc {
    name: "std_msgs/msg/UInt16MultiArray",
    fields: &[
        nested("layout", &MULTI_ARRAY_LAYOUT, false),
        f("data", UINT16 + SEQUENCE),
    ],
};
/// `std_msgs/msg/UInt8MultiArray`.
pub static UINT8_MULTI_ARRAY: TypeDesc = TypeDesc {
    name: "std_msgs/msg/UInt8MultiArray",
    fields: &[
        nested("layout", &MULTI_ARRAY_LAYOUT, false),
        f("data", UINT8 + SEQUENCE),
    ],
};
/// `std_msgs/msg/Bool`.
pub static BOOL: TypeDesc = TypeDesc {
    name: "std_msgs/msg/Bool",
    fields: &[f("data", BOOLEAN)],
};
/// `std_msgs/msg/String`.
pub static STRING_MSG: TypeDesc = TypeDesc {
    name: "std_msgs/msg/String",
    fields: &[f("data", STRING)],
};
/// `sensor_msgs/msg/PointField`.
pub static POINT_FIELD: TypeDesc = TypeDesc {
    name: "sensor_msgs/msg/PointField",
    fields: &[
        f("name", STRING),
        f("offset", UINT32),
        f("datatype", UINT8),
        f("count", UINT32),
    ],
};
/// `sensor_msgs/msg/PointCloud2`.
pub static POINT_CLOUD2: TypeDesc = TypeDesc {
    name: "sensor_msgs/msg/PointCloud2",
    fields: &[
        nested("header", &HEADER, false),
        f("height", UINT32),
        f("width", UINT32),
        nested("fields", &POINT_FIELD, true),
        f("is_bigendian", BOOLEAN),
        f("point_step", UINT32),
        f("row_step", UINT32),
        f("data", UINT8 + SEQUENCE),
        f("is_dense", BOOLEAN),
    ],
};

/// Every type of this module (for tests and docs).
pub static ALL: &[&TypeDesc] = &[
    &TIME,
    &HEADER,
    &JOINT_STATE,
    &MULTI_ARRAY_DIMENSION,
    &MULTI_ARRAY_LAYOUT,
    &FLOAT64_MULTI_ARRAY,
    &UINT16_MULTI_ARRAY,
    &UINT8_MULTI_ARRAY,
    &BOOL,
    &STRING_MSG,
    &POINT_FIELD,
    &POINT_CLOUD2,
];

fn json_str(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 || (c as u32) > 0x7e => {
                let mut buf = [0u16; 2];
                for u in c.encode_utf16(&mut buf) {
                    let _ = write!(out, "\\u{u:04x}");
                }
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

fn describe(out: &mut String, t: &TypeDesc) {
    out.push_str("{\"type_name\": ");
    json_str(out, t.name);
    out.push_str(", \"fields\": [");
    for (i, fd) in t.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        out.push_str("{\"name\": ");
        json_str(out, fd.name);
        let _ = write!(
            out,
            ", \"type\": {{\"type_id\": {}, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": ",
            fd.type_id
        );
        json_str(out, fd.nested.map_or("", |n| n.name));
        out.push_str("}}");
    }
    out.push_str("]}");
}

fn referenced(t: &'static TypeDesc, into: &mut Vec<&'static TypeDesc>) {
    for fd in t.fields {
        if let Some(n) = fd.nested
            && !into.iter().any(|x| x.name == n.name)
        {
            into.push(n);
            referenced(n, into);
        }
    }
}

impl TypeDesc {
    /// The JSON text RIHS01 hashes.
    pub fn hashable_json(&'static self) -> String {
        let mut refs = Vec::new();
        referenced(self, &mut refs);
        refs.sort_by_key(|t| t.name);
        let mut out = String::from("{\"type_description\": ");
        describe(&mut out, self);
        out.push_str(", \"referenced_type_descriptions\": [");
        for (i, r) in refs.iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            describe(&mut out, r);
        }
        out.push_str("]}");
        out
    }

    /// `RIHS01_` and the SHA-256 of [`TypeDesc::hashable_json`] in hex.
    pub fn rihs01(&'static self) -> String {
        let digest = Sha256::digest(self.hashable_json().as_bytes());
        let mut s = String::from("RIHS01_");
        for b in digest {
            let _ = write!(s, "{b:02x}");
        }
        s
    }

    /// The DDS-mangled name rmw_zenoh puts into key expressions:
    /// `std_msgs/msg/String` → `std_msgs::msg::dds_::String_`.
    pub fn dds_name(&self) -> String {
        let (pkg_ns, name) = self.name.rsplit_once('/').expect("package/msg/Name");
        format!("{}::dds_::{name}_", pkg_ns.replace('/', "::"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn string_hash_matches_rmw_zenohs_design_document() {
        assert_eq!(
            STRING_MSG.rihs01(),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
    }

    #[test]
    fn dds_names() {
        assert_eq!(STRING_MSG.dds_name(), "std_msgs::msg::dds_::String_");
        assert_eq!(
            JOINT_STATE.dds_name(),
            "sensor_msgs::msg::dds_::JointState_"
        );
    }

    #[test]
    fn references_are_transitive_and_sorted() {
        let j = JOINT_STATE.hashable_json();
        let h = j.find("\"type_name\": \"std_msgs/msg/Header\"").unwrap();
        let t = j
            .find("\"type_name\": \"builtin_interfaces/msg/Time\"")
            .unwrap();
        assert!(t < h, "sorted by name: {j}");
    }
}
