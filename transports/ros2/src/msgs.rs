//! The ROS 2 messages priostack reads and writes, as CDR, mapped onto and
//! from priostack's own topics (`core/wire`):
//!
//! | priostack | ROS 2 type | mapping |
//! |---|---|---|
//! | joint state (in) | `sensor_msgs/msg/JointState` | by joint name onto the URDF chain; any order, extra joints ignored; `header.stamp` (or the attachment's source timestamp when it is zero) |
//! | joint command (out) | `std_msgs/msg/Float64MultiArray` | `data` = q̇ in chain order, empty layout (what ros2_control's `JointGroupVelocityController` takes) |
//! | stop flag (out) | `std_msgs/msg/Bool` | on `<command topic>_stopping` |
//! | tactile frame (in) | `std_msgs/msg/UInt16MultiArray` | `data` = raw taxel values in calibration order |
//! | ToF frame (in) | `sensor_msgs/msg/PointCloud2` | `height` sensors × `width` zones, fields `distance` (UINT16, mm) and `status` (UINT8) |
//! | bytes (in) | `std_msgs/msg/UInt8MultiArray` | `data` |
//! | monitoring (out) | `std_msgs/msg/String` | the monitoring JSON |
//!
//! Decoders never allocate: they read the CDR in place and write the
//! priostack message into the caller's buffer.

use crate::cdr::{CdrError, F64s, Reader, Writer};
use crate::typehash::{self, TypeDesc};
use priostack_wire::{self as wire, MsgType, Stamper};

/// Joint names a JointState may carry (the chain's and any others).
pub const MAX_NAMES: usize = 256;
/// PointField datatype `UINT8`.
pub const POINT_UINT8: u8 = 2;
/// PointField datatype `UINT16`.
pub const POINT_UINT16: u8 = 4;

/// Why a ROS 2 message was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MsgError {
    /// Not readable as its type.
    #[error("malformed CDR: {0}")]
    Cdr(#[from] CdrError),
    /// A chain joint is not among the message's names.
    #[error("JointState has no joint `{0}` of the robot's chain")]
    MissingJoint(String),
    /// A name appears twice.
    #[error("JointState names joint `{0}` twice")]
    DuplicateJoint(String),
    /// More names than [`MAX_NAMES`].
    #[error("JointState has {0} names, more than the {MAX_NAMES} accepted")]
    TooManyNames(usize),
    /// An array's length differs from `name`'s.
    #[error("JointState `{field}` has {found} values for {names} names")]
    Length {
        /// `position` / `velocity`.
        field: &'static str,
        /// Its length.
        found: usize,
        /// Names.
        names: usize,
    },
    /// A chain joint's value is NaN or infinite.
    #[error("JointState `{field}` of joint `{joint}` is {value}")]
    NotFinite {
        /// `position` / `velocity`.
        field: &'static str,
        /// The joint.
        joint: String,
        /// The value.
        value: f64,
    },
    /// A point cloud that is not a ToF frame.
    #[error("PointCloud2 is not a ToF frame: {0}")]
    Cloud(&'static str),
    /// `header.stamp` is not on the publisher's wall clock.
    #[error(
        "header.stamp {header_s:.3} s is {gap_s:.1} s away from the publisher's clock ({source_s:.3} s, the attachment's source timestamp): a simulator's clock (use_sim_time)? Set `[ros2] stamps = \"source\"` to use the publication time"
    )]
    Clock {
        /// `header.stamp`, s.
        header_s: f64,
        /// The attachment's source timestamp, s.
        source_s: f64,
        /// Their distance, s.
        gap_s: f64,
    },
    /// The result does not fit the subscriber's buffer.
    #[error("the message needs {need} bytes, the input was opened for {have}")]
    TooLarge {
        /// Bytes needed.
        need: usize,
        /// Buffer size.
        have: usize,
    },
}

/// What a ROS 2 topic of priostack carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RosMsg {
    /// `sensor_msgs/msg/JointState`.
    JointState,
    /// `std_msgs/msg/Float64MultiArray`.
    Float64MultiArray,
    /// `std_msgs/msg/UInt16MultiArray`.
    UInt16MultiArray,
    /// `std_msgs/msg/UInt8MultiArray`.
    UInt8MultiArray,
    /// `sensor_msgs/msg/PointCloud2`.
    PointCloud2,
    /// `std_msgs/msg/Bool`.
    Bool,
    /// `std_msgs/msg/String`.
    String,
}

impl RosMsg {
    /// Its type description.
    pub fn desc(self) -> &'static TypeDesc {
        match self {
            RosMsg::JointState => &typehash::JOINT_STATE,
            RosMsg::Float64MultiArray => &typehash::FLOAT64_MULTI_ARRAY,
            RosMsg::UInt16MultiArray => &typehash::UINT16_MULTI_ARRAY,
            RosMsg::UInt8MultiArray => &typehash::UINT8_MULTI_ARRAY,
            RosMsg::PointCloud2 => &typehash::POINT_CLOUD2,
            RosMsg::Bool => &typehash::BOOL,
            RosMsg::String => &typehash::STRING_MSG,
        }
    }

    /// The ROS type carrying priostack's `t` on a ROS 2 topic.
    pub fn for_wire(t: MsgType) -> RosMsg {
        match t {
            MsgType::JointState => RosMsg::JointState,
            MsgType::JointCommand => RosMsg::Float64MultiArray,
            MsgType::Tactile => RosMsg::UInt16MultiArray,
            MsgType::Tof => RosMsg::PointCloud2,
            MsgType::Bytes => RosMsg::UInt8MultiArray,
        }
    }

    /// The ROS type whose DDS name is `dds` (from a key expression).
    pub fn from_dds_name(dds: &str) -> Option<RosMsg> {
        [
            RosMsg::JointState,
            RosMsg::Float64MultiArray,
            RosMsg::UInt16MultiArray,
            RosMsg::UInt8MultiArray,
            RosMsg::PointCloud2,
            RosMsg::Bool,
            RosMsg::String,
        ]
        .into_iter()
        .find(|m| m.desc().dds_name() == dds)
    }
}

/// Seconds and nanoseconds of a `builtin_interfaces/msg/Time` as ns since
/// the epoch (`None` for a negative time).
fn stamp_ns(sec: i32, nanosec: u32) -> Option<u64> {
    u64::try_from(sec)
        .ok()
        .map(|s| s * 1_000_000_000 + u64::from(nanosec))
}

fn write_header(w: &mut Writer<'_>, stamp_ns: u64, frame_id: &str) {
    w.i32((stamp_ns / 1_000_000_000).min(i32::MAX as u64) as i32);
    w.u32((stamp_ns % 1_000_000_000) as u32);
    w.string(frame_id);
}

fn read_header<'a>(r: &mut Reader<'a>) -> Result<(Option<u64>, &'a str), CdrError> {
    let sec = r.i32()?;
    let nanosec = r.u32()?;
    Ok((stamp_ns(sec, nanosec), r.string()?))
}

fn skip_layout(r: &mut Reader<'_>) -> Result<(), CdrError> {
    // dim: MultiArrayDimension[] (label, size, stride), then data_offset.
    let n = r.seq_len(12)?;
    for _ in 0..n {
        r.string()?;
        r.u32()?;
        r.u32()?;
    }
    r.u32()?;
    Ok(())
}

fn write_empty_layout(w: &mut Writer<'_>) {
    w.seq_len(0);
    w.u32(0);
}

/// Which time a sample's priostack stamp (its age, its order) is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Stamps {
    /// `header.stamp` (acquisition time), for messages with a header; it
    /// must be within [`MAX_CLOCK_GAP_NS`] of the publisher's clock, else
    /// the sample is refused ([`MsgError::Clock`]). Messages without a
    /// header, or a zero stamp: the source timestamp.
    #[default]
    Header,
    /// The attachment's source timestamp (the publisher's wall clock at
    /// publication) always: for publishers that stamp with a simulator's
    /// clock (`use_sim_time`).
    Source,
}

/// How far `header.stamp` may be from the publisher's wall clock, ns.
pub const MAX_CLOCK_GAP_NS: u64 = 1_000_000_000;

/// Where a priostack message is rebuilt: the publisher run (from the GID),
/// the sequence (from the attachment) and the stamp to use when the message
/// has none.
#[derive(Clone, Copy, Debug)]
pub struct Origin {
    /// `Header::publisher` to write.
    pub publisher: u32,
    /// `Header::sequence` to write.
    pub sequence: u64,
    /// The attachment's source timestamp, ns.
    pub source_ns: u64,
    /// Which stamp to use.
    pub stamps: Stamps,
}

impl Origin {
    /// The priostack stamp of a message whose `header.stamp` is `header`.
    fn stamp(&self, header: Option<u64>) -> Result<u64, MsgError> {
        let h = match (self.stamps, header) {
            (Stamps::Header, Some(h)) if h > 0 => h,
            _ => return Ok(self.source_ns),
        };
        let gap = h.abs_diff(self.source_ns);
        if gap > MAX_CLOCK_GAP_NS {
            return Err(MsgError::Clock {
                header_s: h as f64 * 1e-9,
                source_s: self.source_ns as f64 * 1e-9,
                gap_s: gap as f64 * 1e-9,
            });
        }
        Ok(h)
    }
}

fn too_large(e: wire::EncodeError, have: usize) -> MsgError {
    match e {
        wire::EncodeError::BufferTooSmall { need, .. } => MsgError::TooLarge { need, have },
        _ => MsgError::Cloud("shape"),
    }
}

/// Decodes `sensor_msgs/msg/JointState` onto one chain, with scratch sized
/// at start-up.
#[derive(Debug)]
pub struct JointStateDecoder {
    chain: Vec<String>,
    index: Vec<Option<usize>>,
    q: Vec<f64>,
    qdot: Vec<f64>,
    seen: Vec<bool>,
}

impl JointStateDecoder {
    /// For the chain's joints, in chain order.
    pub fn new(chain: &[String]) -> JointStateDecoder {
        JointStateDecoder {
            chain: chain.to_vec(),
            index: vec![None; MAX_NAMES],
            q: vec![0.0; chain.len()],
            qdot: vec![0.0; chain.len()],
            seen: vec![false; chain.len()],
        }
    }

    /// Bytes of the priostack joint state this writes.
    pub fn wire_len(&self) -> usize {
        wire::joint_state_len(self.chain.len())
    }

    fn check(
        &self,
        values: F64s<'_>,
        field: &'static str,
        names: usize,
        out: &mut [f64],
    ) -> Result<(), MsgError> {
        if values.len() != names {
            return Err(MsgError::Length {
                field,
                found: values.len(),
                names,
            });
        }
        for (i, v) in values.iter().enumerate() {
            if let Some(j) = self.index[i] {
                if !v.is_finite() {
                    return Err(MsgError::NotFinite {
                        field,
                        joint: self.chain[j].clone(),
                        value: v,
                    });
                }
                out[j] = v;
            }
        }
        Ok(())
    }

    /// Decode `payload` into a priostack joint state in `out`; its length.
    pub fn decode(&mut self, payload: &[u8], o: Origin, out: &mut [u8]) -> Result<usize, MsgError> {
        let mut r = Reader::new(payload)?;
        let (stamp, _frame) = read_header(&mut r)?;
        let n = r.seq_len(4)?;
        if n > MAX_NAMES {
            return Err(MsgError::TooManyNames(n));
        }
        self.seen.fill(false);
        for i in 0..n {
            let name = r.string()?;
            let j = self.chain.iter().position(|c| c == name);
            if let Some(j) = j {
                if self.seen[j] {
                    return Err(MsgError::DuplicateJoint(name.to_owned()));
                }
                self.seen[j] = true;
            }
            self.index[i] = j;
        }
        if let Some(j) = self.seen.iter().position(|s| !s) {
            return Err(MsgError::MissingJoint(self.chain[j].clone()));
        }
        let position = r.f64_seq()?;
        let velocity = r.f64_seq()?;
        let _effort = r.f64_seq()?;
        let mut q = std::mem::take(&mut self.q);
        let mut qdot = std::mem::take(&mut self.qdot);
        let checked = self
            .check(position, "position", n, &mut q)
            .and_then(|()| self.check(velocity, "velocity", n, &mut qdot));
        let written = checked.and_then(|()| {
            let stamp_ns = o.stamp(stamp)?;
            Stamper::resume(o.publisher, o.sequence)
                .joint_state(out, stamp_ns, &q, &qdot)
                .map_err(|e| too_large(e, out.len()))
        });
        self.q = q;
        self.qdot = qdot;
        written
    }
}

/// Encode a `sensor_msgs/msg/JointState` (for plants and tests).
pub fn encode_joint_state<S: AsRef<str>>(
    out: &mut Vec<u8>,
    stamp_ns: u64,
    names: &[S],
    q: &[f64],
    qdot: &[f64],
) {
    let mut w = Writer::new(out);
    write_header(&mut w, stamp_ns, "");
    w.seq_len(names.len());
    for n in names {
        w.string(n.as_ref());
    }
    w.f64_seq(q.iter().copied());
    w.f64_seq(qdot.iter().copied());
    w.f64_seq(std::iter::empty());
}

/// Encode q̇ as a `std_msgs/msg/Float64MultiArray`.
pub fn encode_command(out: &mut Vec<u8>, qdot: &[f64]) {
    let mut w = Writer::new(out);
    write_empty_layout(&mut w);
    w.f64_seq(qdot.iter().copied());
}

/// Encode a `std_msgs/msg/Bool`.
pub fn encode_bool(out: &mut Vec<u8>, v: bool) {
    Writer::new(out).bool(v);
}

/// Encode a `std_msgs/msg/String`.
pub fn encode_string(out: &mut Vec<u8>, s: &str) {
    Writer::new(out).string(s);
}

/// Encode raw taxels as a `std_msgs/msg/UInt16MultiArray`.
pub fn encode_tactile(out: &mut Vec<u8>, raw: &[u16]) {
    let mut w = Writer::new(out);
    write_empty_layout(&mut w);
    w.u16_seq(raw);
}

/// Encode bytes as a `std_msgs/msg/UInt8MultiArray`.
pub fn encode_bytes(out: &mut Vec<u8>, data: &[u8]) {
    let mut w = Writer::new(out);
    write_empty_layout(&mut w);
    w.u8_seq(data);
}

/// Encode a ToF frame as a `sensor_msgs/msg/PointCloud2` (`height` sensors,
/// `width` zones, 4-byte points: `distance` UINT16 at 0, `status` UINT8 at 2).
pub fn encode_tof(
    out: &mut Vec<u8>,
    stamp_ns: u64,
    sensors: u16,
    zones: u16,
    distance_mm: &[u16],
    status: &[u8],
) {
    let mut w = Writer::new(out);
    write_header(&mut w, stamp_ns, "");
    w.u32(u32::from(sensors));
    w.u32(u32::from(zones));
    w.seq_len(2);
    for (name, offset, datatype) in [("distance", 0, POINT_UINT16), ("status", 2, POINT_UINT8)] {
        w.string(name);
        w.u32(offset);
        w.u8(datatype);
        w.u32(1);
    }
    w.bool(false);
    w.u32(4);
    w.u32(4 * u32::from(zones));
    w.seq_len(4 * distance_mm.len());
    for (d, s) in distance_mm.iter().zip(status) {
        let [a, b] = d.to_le_bytes();
        for byte in [a, b, *s, 0] {
            w.u8(byte);
        }
    }
    w.bool(true);
}

/// Decode a `std_msgs/msg/Float64MultiArray` command (for plants and tests):
/// the values.
pub fn decode_command(payload: &[u8]) -> Result<F64s<'_>, MsgError> {
    let mut r = Reader::new(payload)?;
    skip_layout(&mut r)?;
    Ok(r.f64_seq()?)
}

/// Decode one of the messages that carry priostack sensor data (tactile,
/// ToF, bytes, or a command) into the priostack message `out`.
pub fn decode_sensor(
    msg: RosMsg,
    payload: &[u8],
    o: Origin,
    out: &mut [u8],
) -> Result<usize, MsgError> {
    let mut s = Stamper::resume(o.publisher, o.sequence);
    let have = out.len();
    let mut r = Reader::new(payload)?;
    match msg {
        RosMsg::UInt16MultiArray => {
            skip_layout(&mut r)?;
            let raw = r.u16_seq()?;
            let n = raw.len() / 2;
            let len = wire::tactile_len(n);
            if len > have {
                return Err(MsgError::TooLarge { need: len, have });
            }
            // Header and prefix through the stamper, values straight from CDR.
            s.tactile(&mut out[..wire::tactile_len(0)], o.source_ns, &[])
                .map_err(|e| too_large(e, have))?;
            rewrite_count(out, n as u32, 0, len);
            out[wire::HEADER_LEN + wire::PREFIX_LEN..len].copy_from_slice(raw);
            Ok(len)
        }
        RosMsg::UInt8MultiArray => {
            skip_layout(&mut r)?;
            let data = r.u8_seq()?;
            s.bytes(out, o.source_ns, data)
                .map_err(|e| too_large(e, have))
        }
        RosMsg::Float64MultiArray => {
            skip_layout(&mut r)?;
            let v = r.f64_seq()?;
            let n = v.len();
            let len = wire::joint_command_len(n);
            if len > have {
                return Err(MsgError::TooLarge { need: len, have });
            }
            s.joint_command(&mut out[..wire::joint_command_len(0)], o.source_ns, &[], 0)
                .map_err(|e| too_large(e, have))?;
            rewrite_count(out, n as u32, 0, len);
            for (i, x) in v.iter().enumerate() {
                let at = wire::HEADER_LEN + wire::PREFIX_LEN + 8 * i;
                out[at..at + 8].copy_from_slice(&x.to_le_bytes());
            }
            Ok(len)
        }
        RosMsg::PointCloud2 => decode_tof(&mut r, &mut s, o, out),
        RosMsg::JointState | RosMsg::Bool | RosMsg::String => {
            Err(MsgError::Cloud("not a sensor message type"))
        }
    }
}

/// Set the first prefix word and `body_len` of a message written for zero
/// elements, now that `len` bytes of elements follow.
fn rewrite_count(out: &mut [u8], count: u32, second: u32, len: usize) {
    // Header: magic 4, version 2, type 2, publisher 4, body_len 4.
    out[12..16].copy_from_slice(&((len - wire::HEADER_LEN) as u32).to_le_bytes());
    out[wire::HEADER_LEN..wire::HEADER_LEN + 4].copy_from_slice(&count.to_le_bytes());
    out[wire::HEADER_LEN + 4..wire::HEADER_LEN + 8].copy_from_slice(&second.to_le_bytes());
}

fn decode_tof(
    r: &mut Reader<'_>,
    s: &mut Stamper,
    o: Origin,
    out: &mut [u8],
) -> Result<usize, MsgError> {
    let have = out.len();
    let (stamp, _frame) = read_header(r)?;
    let height = r.u32()?;
    let width = r.u32()?;
    let nfields = r.seq_len(13)?;
    let mut distance = None;
    let mut status = None;
    for _ in 0..nfields {
        let name = r.string()?;
        let offset = r.u32()?;
        let datatype = r.u8()?;
        let count = r.u32()?;
        match name {
            "distance" if datatype == POINT_UINT16 && count == 1 => distance = Some(offset),
            "distance" => return Err(MsgError::Cloud("`distance` must be one UINT16 (mm)")),
            "status" if datatype == POINT_UINT8 && count == 1 => status = Some(offset),
            "status" => return Err(MsgError::Cloud("`status` must be one UINT8")),
            _ => {}
        }
    }
    let (Some(d_at), Some(s_at)) = (distance, status) else {
        return Err(MsgError::Cloud(
            "fields `distance` and `status` are required",
        ));
    };
    if r.bool()? {
        return Err(MsgError::Cloud("big-endian point data"));
    }
    let point_step = r.u32()? as usize;
    let row_step = r.u32()? as usize;
    let data = r.u8_seq()?;
    let (Ok(sensors), Ok(zones)) = (u16::try_from(height), u16::try_from(width)) else {
        return Err(MsgError::Cloud("more than 65535 sensors or zones"));
    };
    let (w, h) = (usize::from(zones), usize::from(sensors));
    let fits = |at: u32, size: usize| at as usize + size <= point_step;
    if !fits(d_at, 2) || !fits(s_at, 1) {
        return Err(MsgError::Cloud("a field lies outside `point_step`"));
    }
    if row_step < point_step * w || data.len() < row_step * h {
        return Err(MsgError::Cloud("`data` is shorter than height × row_step"));
    }
    let n = w * h;
    let len = wire::tof_len(n);
    if len > have {
        return Err(MsgError::TooLarge { need: len, have });
    }
    let stamp_ns = o.stamp(stamp)?;
    s.tof(&mut out[..wire::tof_len(0)], stamp_ns, 0, 0, &[], &[])
        .map_err(|e| too_large(e, have))?;
    rewrite_count(out, u32::from(sensors) | (u32::from(zones) << 16), 0, len);
    let body = &mut out[wire::HEADER_LEN + wire::PREFIX_LEN..len];
    let (dist, stat) = body.split_at_mut(2 * n);
    for row in 0..h {
        for col in 0..w {
            let p = row * row_step + col * point_step;
            let k = row * w + col;
            let d = p + d_at as usize;
            dist[2 * k..2 * k + 2].copy_from_slice(&data[d..d + 2]);
            stat[k] = data[p + s_at as usize];
        }
    }
    Ok(len)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn origin() -> Origin {
        Origin {
            publisher: 9,
            sequence: 4,
            source_ns: 5_000_000_000,
            stamps: Stamps::Header,
        }
    }

    fn chain() -> Vec<String> {
        ["j1", "j2", "j3"].map(String::from).to_vec()
    }

    #[test]
    fn joint_state_is_mapped_by_name() {
        let mut p = Vec::new();
        encode_joint_state(
            &mut p,
            5_000_000_123,
            &["gripper", "j3", "j1", "j2"],
            &[9.0, 3.0, 1.0, 2.0],
            &[0.9, 0.3, 0.1, 0.2],
        );
        let mut d = JointStateDecoder::new(&chain());
        let mut out = vec![0u8; d.wire_len()];
        let n = d.decode(&p, origin(), &mut out).unwrap();
        let (h, m) = wire::decode(&out[..n], MsgType::JointState).unwrap();
        assert_eq!((h.publisher, h.sequence, h.stamp_ns), (9, 4, 5_000_000_123));
        let wire::Message::JointState { q, qdot } = m else {
            panic!()
        };
        assert_eq!(q, &[1.0, 2.0, 3.0]);
        assert_eq!(qdot, &[0.1, 0.2, 0.3]);
    }

    #[test]
    fn joint_state_refusals_name_the_joint() {
        let mut d = JointStateDecoder::new(&chain());
        let mut out = vec![0u8; d.wire_len()];
        let mut p = Vec::new();
        encode_joint_state(
            &mut p,
            5_000_000_001,
            &["j1", "j2"],
            &[1.0, 2.0],
            &[0.0, 0.0],
        );
        assert_eq!(
            d.decode(&p, origin(), &mut out).unwrap_err(),
            MsgError::MissingJoint("j3".into())
        );
        encode_joint_state(
            &mut p,
            5_000_000_001,
            &["j1", "j2", "j3", "j2"],
            &[1.0; 4],
            &[0.0; 4],
        );
        assert_eq!(
            d.decode(&p, origin(), &mut out).unwrap_err(),
            MsgError::DuplicateJoint("j2".into())
        );
        encode_joint_state(
            &mut p,
            5_000_000_001,
            &["j1", "j2", "j3"],
            &[1.0, f64::NAN, 1.0],
            &[0.0; 3],
        );
        let e = d.decode(&p, origin(), &mut out).unwrap_err();
        assert!(
            matches!(&e, MsgError::NotFinite { joint, .. } if joint == "j2"),
            "{e}"
        );
        encode_joint_state(&mut p, 5_000_000_001, &["j1", "j2", "j3"], &[1.0; 3], &[]);
        assert_eq!(
            d.decode(&p, origin(), &mut out).unwrap_err(),
            MsgError::Length {
                field: "velocity",
                found: 0,
                names: 3
            }
        );
        // Every truncation of a valid message is an error, never a panic.
        encode_joint_state(
            &mut p,
            5_000_000_001,
            &["j1", "j2", "j3"],
            &[1.0; 3],
            &[0.0; 3],
        );
        for cut in 0..p.len() {
            assert!(
                d.decode(&p[..cut], origin(), &mut out).is_err(),
                "cut {cut}"
            );
        }
        assert!(d.decode(&p, origin(), &mut out).is_ok());
    }

    #[test]
    fn zero_stamp_falls_back_to_the_source_timestamp() {
        let mut p = Vec::new();
        encode_joint_state(&mut p, 0, &["j1", "j2", "j3"], &[0.0; 3], &[0.0; 3]);
        let mut d = JointStateDecoder::new(&chain());
        let mut out = vec![0u8; d.wire_len()];
        d.decode(&p, origin(), &mut out).unwrap();
        assert_eq!(wire::header(&out).unwrap().stamp_ns, 5_000_000_000);
    }

    #[test]
    fn a_stamp_off_the_publishers_clock_is_refused_unless_stamps_are_sources() {
        // A simulator's clock: 12 s since its start, the publisher's wall
        // clock 5 s since the epoch in this test.
        let mut p = Vec::new();
        encode_joint_state(
            &mut p,
            12_000_000_000,
            &["j1", "j2", "j3"],
            &[0.0; 3],
            &[0.0; 3],
        );
        let mut d = JointStateDecoder::new(&chain());
        let mut out = vec![0u8; d.wire_len()];
        let e = d.decode(&p, origin(), &mut out).unwrap_err().to_string();
        assert!(
            e.contains("use_sim_time") && e.contains("stamps = \"source\""),
            "{e}"
        );
        let o = Origin {
            stamps: Stamps::Source,
            ..origin()
        };
        d.decode(&p, o, &mut out).unwrap();
        assert_eq!(wire::header(&out).unwrap().stamp_ns, 5_000_000_000);
        // Within a second of the publisher's clock: the header's stamp.
        encode_joint_state(
            &mut p,
            4_600_000_000,
            &["j1", "j2", "j3"],
            &[0.0; 3],
            &[0.0; 3],
        );
        d.decode(&p, origin(), &mut out).unwrap();
        assert_eq!(wire::header(&out).unwrap().stamp_ns, 4_600_000_000);
    }

    #[test]
    fn sensor_messages_round_trip() {
        let mut p = Vec::new();
        let mut out = vec![0u8; 4096];
        encode_tactile(&mut p, &[5, 6, 7]);
        let n = decode_sensor(RosMsg::UInt16MultiArray, &p, origin(), &mut out).unwrap();
        let (_, m) = wire::decode(&out[..n], MsgType::Tactile).unwrap();
        assert_eq!(m, wire::Message::Tactile { raw: &[5, 6, 7] });

        encode_tof(
            &mut p,
            4_999_000_123,
            2,
            3,
            &[1, 2, 3, 4, 5, 6],
            &[0, 5, 0, 5, 0, 255],
        );
        let n = decode_sensor(RosMsg::PointCloud2, &p, origin(), &mut out).unwrap();
        let (h, m) = wire::decode(&out[..n], MsgType::Tof).unwrap();
        assert_eq!(h.stamp_ns, 4_999_000_123);
        let expect = wire::Message::Tof {
            sensors: 2,
            zones: 3,
            distance_mm: &[1, 2, 3, 4, 5, 6],
            status: &[0, 5, 0, 5, 0, 255],
        };
        assert_eq!(m, expect);

        encode_bytes(&mut p, b"xyz");
        let n = decode_sensor(RosMsg::UInt8MultiArray, &p, origin(), &mut out).unwrap();
        let (_, m) = wire::decode(&out[..n], MsgType::Bytes).unwrap();
        assert_eq!(m, wire::Message::Bytes(b"xyz"));

        encode_command(&mut p, &[0.5, -0.25]);
        let n = decode_sensor(RosMsg::Float64MultiArray, &p, origin(), &mut out).unwrap();
        let (_, m) = wire::decode(&out[..n], MsgType::JointCommand).unwrap();
        assert_eq!(
            m,
            wire::Message::JointCommand {
                qdot: &[0.5, -0.25],
                flags: 0
            }
        );
        assert!(decode_sensor(RosMsg::Float64MultiArray, &p, origin(), &mut out[..40]).is_err());
        for cut in 0..p.len() {
            assert!(
                decode_sensor(RosMsg::Float64MultiArray, &p[..cut], origin(), &mut out).is_err()
            );
        }
    }
}
