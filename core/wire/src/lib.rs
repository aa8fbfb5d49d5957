//! The wire format of every topic priostack reads or writes: joint state,
//! joint-velocity command, tactile frame, ToF frame and opaque bytes. The same
//! bytes travel over iceoryx2 (read in place in shared memory) and zenoh, so a
//! sensor board running zenoh-pico, a Python script or a C driver can produce
//! them from `docs/PAYLOADS.md` alone.
//!
//! A message is a 32-byte [`Header`] followed by a fixed 8-byte per-type
//! prefix and then the arrays of that type, every field little-endian and
//! naturally aligned when the message starts on an 8-byte boundary:
//!
//! ```text
//! offset 0   Header      magic "PSTK", schema_version, msg_type, publisher, body_len, sequence, stamp_ns
//! offset 32  prefix      per type (counts), 8 bytes
//! offset 40  arrays      f64 / u16 / u8 values, lengths from the prefix
//! ```
//!
//! Decoding borrows (no copy, no allocation) and refuses anything that does not
//! match: wrong magic, schema version, type, lengths or alignment.

#[cfg(target_endian = "big")]
compile_error!("priostack's wire format is little-endian; big-endian hosts need byte swapping");

use bytemuck::{Pod, Zeroable};

/// `b"PSTK"`: the first four bytes of every message.
pub const MAGIC: [u8; 4] = *b"PSTK";
/// Version of this layout; a decoder refuses any other.
pub const SCHEMA_VERSION: u16 = 1;
/// Bytes of [`Header`].
pub const HEADER_LEN: usize = 32;
/// Bytes of the per-type prefix after the header.
pub const PREFIX_LEN: usize = 8;
/// Messages must start at an address that is a multiple of this.
pub const ALIGN: usize = 8;

/// What a message carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum MsgType {
    /// Measured joint positions and velocities.
    JointState = 1,
    /// Commanded joint velocities.
    JointCommand = 2,
    /// Raw tactile taxel values.
    Tactile = 3,
    /// ToF zone distances and statuses.
    Tof = 4,
    /// Opaque bytes for a plugin.
    Bytes = 5,
}

impl MsgType {
    /// The type with wire code `code`.
    pub fn from_code(code: u16) -> Option<MsgType> {
        Some(match code {
            1 => MsgType::JointState,
            2 => MsgType::JointCommand,
            3 => MsgType::Tactile,
            4 => MsgType::Tof,
            5 => MsgType::Bytes,
            _ => return None,
        })
    }

    /// Lower-case name used in messages and docs.
    pub fn name(self) -> &'static str {
        match self {
            MsgType::JointState => "joint_state",
            MsgType::JointCommand => "joint_command",
            MsgType::Tactile => "tactile",
            MsgType::Tof => "tof",
            MsgType::Bytes => "bytes",
        }
    }
}

/// The fixed header of every message (32 bytes, `#[repr(C)]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct Header {
    /// [`MAGIC`].
    pub magic: [u8; 4],
    /// [`SCHEMA_VERSION`].
    pub schema_version: u16,
    /// A [`MsgType`] code.
    pub msg_type: u16,
    /// Identifies one publisher run: a restarted publisher picks a new value,
    /// which tells subscribers its sequence numbers start again.
    pub publisher: u32,
    /// Bytes after the header (prefix + arrays).
    pub body_len: u32,
    /// Strictly increasing per publisher run.
    pub sequence: u64,
    /// Acquisition time, ns since the UNIX epoch (CLOCK_REALTIME).
    pub stamp_ns: u64,
}

const _: () = assert!(std::mem::size_of::<Header>() == HEADER_LEN);

/// A decoded message, borrowing the bytes it came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message<'a> {
    /// [`MsgType::JointState`].
    JointState {
        /// Positions, rad.
        q: &'a [f64],
        /// Velocities, rad/s.
        qdot: &'a [f64],
    },
    /// [`MsgType::JointCommand`].
    JointCommand {
        /// Commanded velocities, rad/s.
        qdot: &'a [f64],
        /// [`COMMAND_FLAG_STOPPING`] and friends.
        flags: u32,
    },
    /// [`MsgType::Tactile`].
    Tactile {
        /// One raw value per taxel, in calibration order.
        raw: &'a [u16],
    },
    /// [`MsgType::Tof`].
    Tof {
        /// Sensors in the frame.
        sensors: u16,
        /// Zones per sensor.
        zones: u16,
        /// Distances, mm, sensor-major.
        distance_mm: &'a [u16],
        /// Per-zone status.
        status: &'a [u8],
    },
    /// [`MsgType::Bytes`].
    Bytes(&'a [u8]),
}

impl Message<'_> {
    /// The type of this message.
    pub fn msg_type(&self) -> MsgType {
        match self {
            Message::JointState { .. } => MsgType::JointState,
            Message::JointCommand { .. } => MsgType::JointCommand,
            Message::Tactile { .. } => MsgType::Tactile,
            Message::Tof { .. } => MsgType::Tof,
            Message::Bytes(_) => MsgType::Bytes,
        }
    }
}

/// Command flag: the controller is in a safe stop (decelerating or holding).
pub const COMMAND_FLAG_STOPPING: u32 = 1;

/// Why bytes are not a valid message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Shorter than the header and prefix.
    #[error("message of {len} bytes is shorter than the {min}-byte header and prefix")]
    TooShort {
        /// Bytes received.
        len: usize,
        /// Bytes needed.
        min: usize,
    },
    /// Not 8-byte aligned (a transport bug).
    #[error("message at address {addr:#x} is not {ALIGN}-byte aligned")]
    Misaligned {
        /// Address of the first byte.
        addr: usize,
    },
    /// The first four bytes are not `PSTK`.
    #[error("bad magic {found:02x?}, expected \"PSTK\" (not a priostack message)")]
    BadMagic {
        /// What was found.
        found: [u8; 4],
    },
    /// Another schema version.
    #[error("schema version {found}, this build reads version {SCHEMA_VERSION}")]
    SchemaVersion {
        /// What was found.
        found: u16,
    },
    /// An unknown type code.
    #[error("unknown message type code {found}")]
    UnknownType {
        /// What was found.
        found: u16,
    },
    /// A known type, but not the one this topic carries.
    #[error("message type {found} on a topic that carries {expected}", found = .found.name(), expected = .expected.name())]
    WrongType {
        /// Expected type.
        expected: MsgType,
        /// Received type.
        found: MsgType,
    },
    /// `body_len` or the counts in the prefix disagree with the byte count.
    #[error("{what}: body should be {expected} bytes, message has {found}")]
    Length {
        /// Which rule failed.
        what: &'static str,
        /// Bytes implied by the header / prefix.
        expected: usize,
        /// Bytes present.
        found: usize,
    },
}

/// Why a message could not be written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The buffer is smaller than the message.
    #[error("buffer of {have} bytes, message needs {need}")]
    BufferTooSmall {
        /// Bytes needed.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// Arrays of mismatched or oversized lengths.
    #[error("{0}")]
    Shape(&'static str),
}

/// Bytes of a joint-state message for `dof` joints.
pub const fn joint_state_len(dof: usize) -> usize {
    HEADER_LEN + PREFIX_LEN + 16 * dof
}

/// Bytes of a joint-command message for `dof` joints.
pub const fn joint_command_len(dof: usize) -> usize {
    HEADER_LEN + PREFIX_LEN + 8 * dof
}

/// Bytes of a tactile message with `taxels` values.
pub const fn tactile_len(taxels: usize) -> usize {
    HEADER_LEN + PREFIX_LEN + 2 * taxels
}

/// Bytes of a ToF message with `zones_total` zones (sensors × zones each).
pub const fn tof_len(zones_total: usize) -> usize {
    HEADER_LEN + PREFIX_LEN + 3 * zones_total
}

/// Bytes of an opaque message carrying `len` bytes.
pub const fn bytes_len(len: usize) -> usize {
    HEADER_LEN + PREFIX_LEN + len
}

/// Who is publishing and what comes next: stamps headers for one publisher run.
#[derive(Clone, Copy, Debug)]
pub struct Stamper {
    publisher: u32,
    next: u64,
}

impl Stamper {
    /// A publisher run identified by `publisher` (pick a fresh value per run,
    /// e.g. [`Stamper::fresh_id`]); sequences start at 1.
    pub fn new(publisher: u32) -> Stamper {
        Stamper { publisher, next: 1 }
    }

    /// A stamper whose next message gets `sequence`: for a transport that
    /// carries the publisher's run and sequence in its own metadata (ROS 2's
    /// attachment) and rebuilds the header from them.
    pub fn resume(publisher: u32, sequence: u64) -> Stamper {
        Stamper {
            publisher,
            next: sequence,
        }
    }

    /// A publisher id unlikely to repeat across restarts (time and pid mixed).
    pub fn fresh_id() -> u32 {
        let t = now_ns();
        let mixed = t ^ (t >> 32) ^ (u64::from(std::process::id()) << 16);
        // Zero is reserved for "unknown".
        (mixed as u32).max(1)
    }

    /// This run's id.
    pub fn publisher(&self) -> u32 {
        self.publisher
    }

    /// The sequence the next message gets.
    pub fn next_sequence(&self) -> u64 {
        self.next
    }

    fn header(&mut self, msg_type: MsgType, body_len: usize, stamp_ns: u64) -> Header {
        let h = Header {
            magic: MAGIC,
            schema_version: SCHEMA_VERSION,
            msg_type: msg_type as u16,
            publisher: self.publisher,
            body_len: body_len as u32,
            sequence: self.next,
            stamp_ns,
        };
        self.next += 1;
        h
    }

    /// Write a joint-state message into `buf`; returns its length.
    pub fn joint_state(
        &mut self,
        buf: &mut [u8],
        stamp_ns: u64,
        q: &[f64],
        qdot: &[f64],
    ) -> Result<usize, EncodeError> {
        if q.len() != qdot.len() {
            return Err(EncodeError::Shape("q and qdot differ in length"));
        }
        let len = joint_state_len(q.len());
        let body = self.begin(buf, len, MsgType::JointState, stamp_ns, [q.len() as u32, 0])?;
        let (a, b) = body.split_at_mut(8 * q.len());
        a.copy_from_slice(bytemuck::cast_slice(q));
        b.copy_from_slice(bytemuck::cast_slice(qdot));
        Ok(len)
    }

    /// Write a joint-command message into `buf`; returns its length.
    pub fn joint_command(
        &mut self,
        buf: &mut [u8],
        stamp_ns: u64,
        qdot: &[f64],
        flags: u32,
    ) -> Result<usize, EncodeError> {
        let len = joint_command_len(qdot.len());
        let body = self.begin(
            buf,
            len,
            MsgType::JointCommand,
            stamp_ns,
            [qdot.len() as u32, flags],
        )?;
        body.copy_from_slice(bytemuck::cast_slice(qdot));
        Ok(len)
    }

    /// Write a tactile message into `buf`; returns its length.
    pub fn tactile(
        &mut self,
        buf: &mut [u8],
        stamp_ns: u64,
        raw: &[u16],
    ) -> Result<usize, EncodeError> {
        let len = tactile_len(raw.len());
        let body = self.begin(buf, len, MsgType::Tactile, stamp_ns, [raw.len() as u32, 0])?;
        body.copy_from_slice(bytemuck::cast_slice(raw));
        Ok(len)
    }

    /// Write a ToF message into `buf`; returns its length.
    pub fn tof(
        &mut self,
        buf: &mut [u8],
        stamp_ns: u64,
        sensors: u16,
        zones: u16,
        distance_mm: &[u16],
        status: &[u8],
    ) -> Result<usize, EncodeError> {
        let n = usize::from(sensors) * usize::from(zones);
        if distance_mm.len() != n || status.len() != n {
            return Err(EncodeError::Shape(
                "distance_mm and status must each have sensors × zones values",
            ));
        }
        let len = tof_len(n);
        let counts = u32::from(sensors) | (u32::from(zones) << 16);
        let body = self.begin(buf, len, MsgType::Tof, stamp_ns, [counts, 0])?;
        let (a, b) = body.split_at_mut(2 * n);
        a.copy_from_slice(bytemuck::cast_slice(distance_mm));
        b.copy_from_slice(status);
        Ok(len)
    }

    /// Write an opaque message into `buf`; returns its length.
    pub fn bytes(
        &mut self,
        buf: &mut [u8],
        stamp_ns: u64,
        data: &[u8],
    ) -> Result<usize, EncodeError> {
        let len = bytes_len(data.len());
        let body = self.begin(buf, len, MsgType::Bytes, stamp_ns, [data.len() as u32, 0])?;
        body.copy_from_slice(data);
        Ok(len)
    }

    /// Header and prefix into `buf`; returns the array area.
    fn begin<'b>(
        &mut self,
        buf: &'b mut [u8],
        len: usize,
        msg_type: MsgType,
        stamp_ns: u64,
        prefix: [u32; 2],
    ) -> Result<&'b mut [u8], EncodeError> {
        if buf.len() < len {
            return Err(EncodeError::BufferTooSmall {
                need: len,
                have: buf.len(),
            });
        }
        if u32::try_from(len - HEADER_LEN).is_err() {
            return Err(EncodeError::Shape("message longer than 4 GiB"));
        }
        let header = self.header(msg_type, len - HEADER_LEN, stamp_ns);
        buf[..HEADER_LEN].copy_from_slice(bytemuck::bytes_of(&header));
        buf[HEADER_LEN..HEADER_LEN + 4].copy_from_slice(&prefix[0].to_le_bytes());
        buf[HEADER_LEN + 4..HEADER_LEN + 8].copy_from_slice(&prefix[1].to_le_bytes());
        Ok(&mut buf[HEADER_LEN + PREFIX_LEN..len])
    }
}

/// Read the header of `bytes` (checks magic, version, type code and
/// `body_len`, not the body).
pub fn header(bytes: &[u8]) -> Result<Header, DecodeError> {
    let min = HEADER_LEN + PREFIX_LEN;
    if bytes.len() < min {
        return Err(DecodeError::TooShort {
            len: bytes.len(),
            min,
        });
    }
    let h: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_LEN]);
    if h.magic != MAGIC {
        return Err(DecodeError::BadMagic { found: h.magic });
    }
    if h.schema_version != SCHEMA_VERSION {
        return Err(DecodeError::SchemaVersion {
            found: h.schema_version,
        });
    }
    if MsgType::from_code(h.msg_type).is_none() {
        return Err(DecodeError::UnknownType { found: h.msg_type });
    }
    if h.body_len as usize != bytes.len() - HEADER_LEN {
        return Err(DecodeError::Length {
            what: "header body_len",
            expected: h.body_len as usize,
            found: bytes.len() - HEADER_LEN,
        });
    }
    Ok(h)
}

/// Decode `bytes` as a message of type `expected`. Borrows; no copy.
pub fn decode(bytes: &[u8], expected: MsgType) -> Result<(Header, Message<'_>), DecodeError> {
    let h = header(bytes)?;
    let found =
        MsgType::from_code(h.msg_type).ok_or(DecodeError::UnknownType { found: h.msg_type })?;
    if found != expected {
        return Err(DecodeError::WrongType { expected, found });
    }
    if !(bytes.as_ptr() as usize).is_multiple_of(ALIGN) {
        return Err(DecodeError::Misaligned {
            addr: bytes.as_ptr() as usize,
        });
    }
    let p0 = u32::from_le_bytes(bytes[32..36].try_into().expect("4 bytes")) as usize;
    let p1 = u32::from_le_bytes(bytes[36..40].try_into().expect("4 bytes"));
    let arrays = &bytes[HEADER_LEN + PREFIX_LEN..];
    let check = |what, expected: usize| {
        if arrays.len() == expected {
            Ok(())
        } else {
            Err(DecodeError::Length {
                what,
                expected: expected + PREFIX_LEN,
                found: arrays.len() + PREFIX_LEN,
            })
        }
    };
    // The casts cannot fail: lengths are checked and the message start is
    // 8-aligned, so every array (at offset 40, and 40 + 8·n) is aligned.
    let msg = match found {
        MsgType::JointState => {
            check("joint_state with dof from the prefix", 16 * p0)?;
            let (q, qd) = arrays.split_at(8 * p0);
            Message::JointState {
                q: bytemuck::cast_slice(q),
                qdot: bytemuck::cast_slice(qd),
            }
        }
        MsgType::JointCommand => {
            check("joint_command with dof from the prefix", 8 * p0)?;
            Message::JointCommand {
                qdot: bytemuck::cast_slice(arrays),
                flags: p1,
            }
        }
        MsgType::Tactile => {
            check("tactile with taxels from the prefix", 2 * p0)?;
            Message::Tactile {
                raw: bytemuck::cast_slice(arrays),
            }
        }
        MsgType::Tof => {
            let sensors = (p0 & 0xffff) as u16;
            let zones = (p0 >> 16) as u16;
            let n = usize::from(sensors) * usize::from(zones);
            check("tof with sensors × zones from the prefix", 3 * n)?;
            let (d, s) = arrays.split_at(2 * n);
            Message::Tof {
                sensors,
                zones,
                distance_mm: bytemuck::cast_slice(d),
                status: s,
            }
        }
        MsgType::Bytes => {
            check("bytes with length from the prefix", p0)?;
            Message::Bytes(arrays)
        }
    };
    Ok((h, msg))
}

/// Nanoseconds since the UNIX epoch (CLOCK_REALTIME), the clock of
/// [`Header::stamp_ns`].
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// An 8-byte-aligned byte buffer of fixed capacity, for messages that must be
/// decoded in place (a `Vec<u8>` guarantees no alignment).
#[derive(Clone, Debug, Default)]
pub struct AlignedBuf {
    words: Vec<u64>,
    len: usize,
}

impl AlignedBuf {
    /// A buffer holding up to `capacity` bytes.
    pub fn with_capacity(capacity: usize) -> AlignedBuf {
        AlignedBuf {
            words: vec![0; capacity.div_ceil(8)],
            len: 0,
        }
    }

    /// Capacity in bytes.
    pub fn capacity(&self) -> usize {
        self.words.len() * 8
    }

    /// Replace the contents with `data`; `false` (contents unchanged) when it
    /// does not fit.
    pub fn set(&mut self, data: &[u8]) -> bool {
        if data.len() > self.capacity() {
            return false;
        }
        let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut self.words);
        dst[..data.len()].copy_from_slice(data);
        self.len = data.len();
        true
    }

    /// The whole capacity, writable (then [`AlignedBuf::set_len`]).
    pub fn spare(&mut self) -> &mut [u8] {
        bytemuck::cast_slice_mut(&mut self.words)
    }

    /// Declare the first `len` bytes valid (clamped to the capacity).
    pub fn set_len(&mut self, len: usize) {
        self.len = len.min(self.capacity());
    }

    /// The valid bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.words)[..self.len]
    }

    /// Let `fill` write the first `len` bytes (clamped to the capacity) and
    /// return them: how a publisher that owns its buffer takes a message.
    pub fn fill_with(&mut self, len: usize, fill: &mut dyn FnMut(&mut [u8])) -> &[u8] {
        let len = len.min(self.capacity());
        fill(&mut self.spare()[..len]);
        self.set_len(len);
        self.as_bytes()
    }
}

pub mod port;
pub mod ros2_names;

#[cfg(test)]
mod tests;
