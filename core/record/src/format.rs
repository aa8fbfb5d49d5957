//! The JSON side of the format: message bodies, their JSON schemas, and the
//! exact `f64` encoding shared by the writer and the reader.

use priostack_engine::cycle::{InputSample, SampleData, Status};
use serde::ser::{Serialize, SerializeSeq, Serializer};
use serde_json::{Value, json};

/// An owned copy of one input sample.
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedSample {
    /// Publisher's sequence number.
    pub sequence: u64,
    /// Acquisition time, s.
    pub stamp: f64,
    /// Payload.
    pub data: OwnedData,
}

/// An owned [`SampleData`].
#[derive(Clone, Debug, PartialEq)]
pub enum OwnedData {
    /// Raw taxel values.
    Tactile(Vec<u16>),
    /// ToF zones.
    Tof {
        /// Distances, mm.
        distance_mm: Vec<u16>,
        /// Per-zone status.
        status: Vec<u8>,
    },
    /// Opaque bytes.
    Bytes(Vec<u8>),
}

impl OwnedSample {
    /// Copy a borrowed sample.
    pub fn from_sample(s: &InputSample<'_>) -> OwnedSample {
        OwnedSample {
            sequence: s.sequence,
            stamp: s.stamp,
            data: match s.data {
                SampleData::Tactile(r) => OwnedData::Tactile(r.to_vec()),
                SampleData::Tof {
                    distance_mm,
                    status,
                } => OwnedData::Tof {
                    distance_mm: distance_mm.to_vec(),
                    status: status.to_vec(),
                },
                SampleData::Bytes(b) => OwnedData::Bytes(b.to_vec()),
            },
        }
    }

    /// Borrow it as the runtime takes it.
    pub fn as_sample(&self) -> InputSample<'_> {
        InputSample {
            sequence: self.sequence,
            stamp: self.stamp,
            data: match &self.data {
                OwnedData::Tactile(r) => SampleData::Tactile(r),
                OwnedData::Tof {
                    distance_mm,
                    status,
                } => SampleData::Tof {
                    distance_mm,
                    status,
                },
                OwnedData::Bytes(b) => SampleData::Bytes(b),
            },
        }
    }
}

/// One `f64`, as a JSON number when finite, else `"NaN"`, `"inf"` or `"-inf"`.
#[derive(Clone, Copy)]
pub(crate) struct F64(pub f64);

impl Serialize for F64 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(v)
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }
}

/// A slice of `f64`, each as [`F64`].
pub(crate) struct F64s<'a>(pub &'a [f64]);

impl Serialize for F64s<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.0.len()))?;
        for v in self.0 {
            seq.serialize_element(&F64(*v))?;
        }
        seq.end()
    }
}

/// Read back what [`F64`] wrote.
pub(crate) fn f64_from(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => match s.as_str() {
            "NaN" => Some(f64::NAN),
            "inf" => Some(f64::INFINITY),
            "-inf" => Some(f64::NEG_INFINITY),
            _ => None,
        },
        _ => None,
    }
}

pub(crate) fn f64s_from(v: &Value) -> Option<Vec<f64>> {
    v.as_array()?.iter().map(f64_from).collect()
}

fn ints_from<T: TryFrom<u64>>(v: &Value) -> Option<Vec<T>> {
    v.as_array()?
        .iter()
        .map(|x| x.as_u64().and_then(|x| T::try_from(x).ok()))
        .collect()
}

pub(crate) fn status_str(s: Status) -> &'static str {
    match s {
        Status::Running => "running",
        Status::Stopping => "stopping",
        Status::Stopped => "stopped",
    }
}

pub(crate) fn status_from(s: &str) -> Option<Status> {
    match s {
        "running" => Some(Status::Running),
        "stopping" => Some(Status::Stopping),
        "stopped" => Some(Status::Stopped),
        _ => None,
    }
}

/// Body of a `/priostack/cycle` message.
#[derive(serde::Serialize)]
pub(crate) struct CycleMsg<'a> {
    pub cycle: u64,
    pub time: F64,
    pub q: F64s<'a>,
    pub command: F64s<'a>,
    pub status: &'static str,
}

/// Body of a `/priostack/input/<name>` message.
#[derive(serde::Serialize)]
pub(crate) struct InputMsg<'a> {
    pub cycle: u64,
    pub input: &'a str,
    pub sequence: u64,
    pub stamp: F64,
    pub kind: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub raw: Option<&'a [u16]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_mm: Option<&'a [u16]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status: Option<&'a [u8]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bytes: Option<&'a [u8]>,
}

impl<'a> InputMsg<'a> {
    pub fn new(cycle: u64, input: &'a str, s: &InputSample<'a>) -> InputMsg<'a> {
        let mut m = InputMsg {
            cycle,
            input,
            sequence: s.sequence,
            stamp: F64(s.stamp),
            kind: "bytes",
            raw: None,
            distance_mm: None,
            status: None,
            bytes: None,
        };
        match s.data {
            SampleData::Tactile(r) => {
                m.kind = "tactile";
                m.raw = Some(r);
            }
            SampleData::Tof {
                distance_mm,
                status,
            } => {
                m.kind = "tof";
                m.distance_mm = Some(distance_mm);
                m.status = Some(status);
            }
            SampleData::Bytes(b) => m.bytes = Some(b),
        }
        m
    }
}

/// Decode an input message body: (cycle, sample), or what is wrong.
pub(crate) fn input_from(v: &Value) -> Result<(u64, OwnedSample), &'static str> {
    let cycle = v["cycle"]
        .as_u64()
        .ok_or("`cycle` is not an unsigned integer")?;
    let sequence = v["sequence"]
        .as_u64()
        .ok_or("`sequence` is not an unsigned integer")?;
    let stamp = f64_from(&v["stamp"]).ok_or("`stamp` is not a number")?;
    let data = match v["kind"].as_str() {
        Some("tactile") => OwnedData::Tactile(ints_from(&v["raw"]).ok_or("`raw` is not [u16]")?),
        Some("tof") => OwnedData::Tof {
            distance_mm: ints_from(&v["distance_mm"]).ok_or("`distance_mm` is not [u16]")?,
            status: ints_from(&v["status"]).ok_or("`status` is not [u8]")?,
        },
        Some("bytes") => OwnedData::Bytes(ints_from(&v["bytes"]).ok_or("`bytes` is not [u8]")?),
        _ => return Err("`kind` is not tactile, tof or bytes"),
    };
    Ok((
        cycle,
        OwnedSample {
            sequence,
            stamp,
            data,
        },
    ))
}

fn float() -> Value {
    json!({"anyOf": [
        {"type": "number"},
        {"type": "string", "enum": ["NaN", "inf", "-inf"]}
    ], "description": "IEEE-754 double: shortest round-trip decimal; non-finite as a string"})
}

fn uints(max: u64, what: &str) -> Value {
    json!({"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": max},
           "description": what})
}

const DRAFT: &str = "https://json-schema.org/draft/2020-12/schema";

/// The JSON schema of `/priostack/cycle`.
pub(crate) fn cycle_schema() -> Value {
    json!({
        "$schema": DRAFT,
        "title": "priostack.cycle",
        "description": "One control cycle: what the runtime was given and what it commanded.",
        "type": "object",
        "properties": {
            "cycle": {"type": "integer", "minimum": 1, "description": "1-based cycle index in this recording"},
            "time": float(),
            "q": {"type": "array", "items": float(), "description": "joint positions given to the cycle, rad"},
            "command": {"type": "array", "items": float(), "description": "commanded joint velocities, rad/s"},
            "status": {"type": "string", "enum": ["running", "stopping", "stopped"]}
        },
        "required": ["cycle", "time", "q", "command", "status"]
    })
}

/// The JSON schema of `/priostack/input/<name>`.
pub(crate) fn input_schema() -> Value {
    json!({
        "$schema": DRAFT,
        "title": "priostack.input_sample",
        "description": "A new sample of one input, as given to the cycle `cycle`. Payload fields by kind: tactile: raw; tof: distance_mm and status; bytes: bytes.",
        "type": "object",
        "properties": {
            "cycle": {"type": "integer", "minimum": 1, "description": "first cycle that was given this sample"},
            "input": {"type": "string"},
            "sequence": {"type": "integer", "minimum": 0},
            "stamp": float(),
            "kind": {"type": "string", "enum": ["tactile", "tof", "bytes"]},
            "raw": uints(u16::MAX.into(), "raw taxel values, calibration order"),
            "distance_mm": uints(u16::MAX.into(), "ToF zone distances, mm, sensor-major"),
            "status": uints(u8::MAX.into(), "ToF zone status"),
            "bytes": uints(u8::MAX.into(), "opaque payload bytes")
        },
        "required": ["cycle", "input", "sequence", "stamp", "kind"],
        "allOf": [
            {"if": {"properties": {"kind": {"const": "tactile"}}}, "then": {"required": ["raw"]}},
            {"if": {"properties": {"kind": {"const": "tof"}}}, "then": {"required": ["distance_mm", "status"]}},
            {"if": {"properties": {"kind": {"const": "bytes"}}}, "then": {"required": ["bytes"]}}
        ]
    })
}

/// The JSON schema of `/priostack/stack`.
pub(crate) fn stack_schema() -> Value {
    json!({
        "$schema": DRAFT,
        "title": "priostack.stack",
        "description": "The loaded stack (as served by the monitoring stack query) and the recording's own fields.",
        "type": "object",
        "properties": {
            "schema": {"type": "string"},
            "path": {"type": "string", "description": "stack file as the user named it"},
            "text": {"type": "string", "description": "full text of the stack file"},
            "rate_hz": {"type": "number"},
            "robot": {"type": "object"},
            "tasks": {"type": "array", "items": {"type": "object"}},
            "inputs": {"type": "array", "items": {"type": "object"}},
            "output": {"type": "object"},
            "engine_version": {"type": "string"},
            "abi": {"type": "string"},
            "record": {
                "type": "object",
                "properties": {
                    "format": {"const": crate::FORMAT},
                    "dir": {"type": "string", "description": "absolute directory the stack's relative paths resolve against"},
                    "inputs": {"type": "array", "items": {
                        "type": "object",
                        "properties": {"name": {"type": "string"}, "kind": {"type": "string"}, "topic": {"type": "string"}},
                        "required": ["name", "kind", "topic"]
                    }, "description": "inputs in the order the cycle takes samples"}
                },
                "required": ["format", "dir", "inputs"]
            }
        },
        "required": ["path", "text", "record"]
    })
}

/// The JSON schema of `/priostack/monitor`.
pub(crate) fn change_schema() -> Value {
    json!({
        "$schema": DRAFT,
        "title": "priostack.change",
        "description": "A change to the running controller from outside the cycle, applied before cycle `cycle` (priostack ctl, a signal): a stack swap, a task switched off or on, a requested stop",
        "type": "object",
        "properties": {
            "cycle": {"type": "integer"},
            "kind": {"enum": ["swap", "enable", "stop"]},
            "path": {"type": "string"},
            "text": {"type": "string"},
            "task": {"type": "integer"},
            "on": {"type": "boolean"}
        },
        "required": ["cycle", "kind"]
    })
}

pub(crate) fn monitor_schema() -> Value {
    json!({
        "$schema": DRAFT,
        "title": "priostack.monitor",
        "description": format!("A monitoring state of schema {} (docs/MONITORING.md)", priostack_engine::monitor::SCHEMA),
        "type": "object",
        "properties": {
            "schema": {"type": "string"},
            "time": {"type": ["number", "null"]},
            "cycle": {"type": "integer"},
            "status": {"type": "string"},
            "contacts": {"type": "array", "items": {"type": "object"}},
            "obstacles": {"type": "array", "items": {"type": "object"}}
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn round_trip(values: &[f64]) -> Vec<f64> {
        let text = serde_json::to_string(&F64s(values)).unwrap();
        let v: Value = serde_json::from_str(&text).unwrap();
        f64s_from(&v).unwrap()
    }

    #[test]
    fn every_f64_comes_back_with_the_same_bits() {
        let special = [
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            f64::from_bits(1), // smallest subnormal
            -f64::from_bits(1),
            f64::from_bits(0x000f_ffff_ffff_ffff), // largest subnormal
            f64::MAX,
            f64::MIN,
            f64::EPSILON,
            1.0 + f64::EPSILON,
            0.1,
            1.0 / 3.0,
            123456789.0,
            9007199254740993.0, // 2^53 + 1 rounds to 2^53
            1e308,
            5e-324,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let back = round_trip(&special);
        for (a, b) in special.iter().zip(&back) {
            assert_eq!(a.to_bits(), b.to_bits(), "{a:e} came back as {b:e}");
        }
        // Arbitrary bit patterns (NaNs excluded: they come back as the canonical NaN).
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
        let random: Vec<f64> = (0..20_000)
            .map(|_| f64::from_bits(rng.random::<u64>()))
            .filter(|v| !v.is_nan())
            .collect();
        let back = round_trip(&random);
        for (a, b) in random.iter().zip(&back) {
            assert_eq!(a.to_bits(), b.to_bits(), "{a:e} came back as {b:e}");
        }
        // Uniform values in a robot's range exercise the common digit counts.
        let joints: Vec<f64> = (0..20_000).map(|_| rng.random_range(-3.0..3.0)).collect();
        assert_eq!(
            round_trip(&joints)
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
            joints.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn non_finite_values_are_strings() {
        let text =
            serde_json::to_string(&F64s(&[f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0]))
                .unwrap();
        assert_eq!(text, r#"["NaN","inf","-inf",-0.0]"#);
        assert!(round_trip(&[f64::NAN])[0].is_nan());
        assert_eq!(f64_from(&json!("nan")), None);
        assert_eq!(f64_from(&json!(null)), None);
    }

    #[test]
    fn input_messages_decode_to_the_sample_written() {
        let raw = [0u16, 1, 65535, 300];
        let dist = [10u16, 4000];
        let status = [0u8, 255];
        let bytes = [7u8, 0, 255];
        for data in [
            SampleData::Tactile(&raw),
            SampleData::Tof {
                distance_mm: &dist,
                status: &status,
            },
            SampleData::Bytes(&bytes),
        ] {
            let s = InputSample {
                sequence: u64::MAX,
                stamp: -0.0,
                data,
            };
            let text = serde_json::to_string(&InputMsg::new(9, "x", &s)).unwrap();
            let (cycle, back) = input_from(&serde_json::from_str(&text).unwrap()).unwrap();
            assert_eq!(cycle, 9);
            assert_eq!(back, OwnedSample::from_sample(&s), "{text}");
            assert_eq!(back.stamp.to_bits(), (-0.0f64).to_bits());
        }
        // A taxel value out of u16 range is refused, not truncated.
        let bad =
            json!({"cycle": 1, "sequence": 1, "stamp": 0.0, "kind": "tactile", "raw": [65536]});
        assert!(input_from(&bad).is_err());
    }
}
