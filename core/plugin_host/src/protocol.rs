//! The messages between the controller and a plugin host, as laid out in
//! their iceoryx2 samples (both ends are the same build on the same host:
//! native byte order, `#[repr(C)]` records, every array 8-byte aligned).
//!
//! ```text
//! request:  RequestHeader | q[dof] | qd[dof] | frames[links] | contacts[c]
//!           | obstacles[o] | InputHeader[i] | input bytes (each padded to 8)
//! response: ResponseHeader | jacobian[rows × dof] | reference[rows]
//!           | gradient[dof] | activation[rows] | message bytes
//! ```
//!
//! The child reads a request in place, in memory its process maps
//! read-only, and lends the plugin pointers into it. The controller trusts
//! nothing in a response: every length is checked against the task's shape
//! before one value is copied.

use priostack_abi::{PsContact, PsFrame, PsObstacle};

/// First word of every message ("PSIH").
pub const MAGIC: u32 = 0x5053_4948;

/// What a request asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Kind {
    /// Run `update` once.
    Update = 1,
    /// Run `reset`.
    Reset = 2,
    /// Destroy the instance and exit.
    Shutdown = 3,
    /// Answer `Ok` without calling the plugin: sent once at start, so that
    /// both sides have mapped each other's segments before the first cycle.
    Ping = 4,
}

impl Kind {
    fn from_code(code: u32) -> Option<Kind> {
        [Kind::Update, Kind::Reset, Kind::Shutdown, Kind::Ping]
            .into_iter()
            .find(|k| *k as u32 == code)
    }
}

/// How a call ended, in the child's words.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Outcome {
    /// The output follows.
    Ok = 0,
    /// The plugin returned an error status; its message follows.
    PluginError = 1,
    /// The plugin wrote past an output buffer.
    Overflow = 2,
    /// The process is close to its address-space limit (a leak).
    Memory = 3,
    /// The plugin reported more rows than its shape.
    TooManyRows = 4,
}

impl Outcome {
    /// The outcome of `code`.
    pub fn from_code(code: u32) -> Option<Outcome> {
        [
            Outcome::Ok,
            Outcome::PluginError,
            Outcome::Overflow,
            Outcome::Memory,
            Outcome::TooManyRows,
        ]
        .into_iter()
        .find(|k| *k as u32 == code)
    }
}

/// Records that cross the process boundary as their bytes.
///
/// # Safety
/// Implementors are `#[repr(C)]`, have no padding bytes and accept every
/// bit pattern (only integer and float fields), and their alignment is at
/// most 8.
pub unsafe trait Plain: Copy + 'static {}

// SAFETY: a float accepts every bit pattern and has no padding.
unsafe impl Plain for f64 {}
// SAFETY: `#[repr(C)]`, 12 f64 (checked below: 96 bytes, no padding).
unsafe impl Plain for PsFrame {}
// SAFETY: `#[repr(C)]`, 2 u32 then 7 f64: 64 bytes, no padding (checked below).
unsafe impl Plain for PsContact {}
// SAFETY: `#[repr(C)]`, 2 u32, 9 f64, 2 u32: 88 bytes, no padding (checked below).
unsafe impl Plain for PsObstacle {}
// SAFETY: `#[repr(C)]`, integer and float fields only, no padding (checked below).
unsafe impl Plain for RequestHeader {}
// SAFETY: as above.
unsafe impl Plain for InputHeader {}
// SAFETY: as above.
unsafe impl Plain for ResponseHeader {}

const _: () = {
    assert!(std::mem::size_of::<PsFrame>() == 96);
    assert!(std::mem::size_of::<PsContact>() == 64);
    assert!(std::mem::size_of::<PsObstacle>() == 88);
    assert!(std::mem::size_of::<RequestHeader>() == 64);
    assert!(std::mem::size_of::<InputHeader>() == 40);
    assert!(std::mem::size_of::<ResponseHeader>() == 48);
};

/// The fixed part of a request.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RequestHeader {
    /// [`MAGIC`].
    pub magic: u32,
    /// A [`Kind`].
    pub kind: u32,
    /// Increases by one per request; the response repeats it.
    pub serial: u64,
    /// Controller cycle.
    pub cycle: u64,
    /// Controller time, s.
    pub time: f64,
    /// Cycle period, s.
    pub dt: f64,
    /// Joints.
    pub dof: u32,
    /// Link frames.
    pub links: u32,
    /// Contacts.
    pub contacts: u32,
    /// Obstacles.
    pub obstacles: u32,
    /// Inputs.
    pub inputs: u32,
    /// Zero.
    pub reserved: u32,
}

/// One input of a request (its bytes later in the request).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InputHeader {
    /// `PS_INPUT_*` kind.
    pub kind: u32,
    /// 1 when fresh.
    pub fresh: u32,
    /// Sequence of the latest sample.
    pub sequence: u64,
    /// Its stamp, ns.
    pub stamp_ns: u64,
    /// Offset of its bytes from the start of the request.
    pub offset: u64,
    /// Length of its bytes.
    pub len: u64,
}

/// The fixed part of a response.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ResponseHeader {
    /// [`MAGIC`].
    pub magic: u32,
    /// An [`Outcome`].
    pub outcome: u32,
    /// The request's serial.
    pub serial: u64,
    /// The plugin's status.
    pub status: i32,
    /// Rows written.
    pub rows: u32,
    /// `PS_FLAG_*` bits.
    pub flags: u32,
    /// The plugin's phase.
    pub phase: u32,
    /// The plugin's residual.
    pub residual: f64,
    /// Address space in use, MiB (with [`Outcome::Memory`]).
    pub used_mb: u32,
    /// Bytes of message after the arrays.
    pub message_len: u32,
}

/// `v` as its bytes.
pub fn bytes_of<T: Plain>(v: &[T]) -> &[u8] {
    // SAFETY: `T: Plain` has no padding, so every byte of `v` is initialised.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast(), std::mem::size_of_val(v)) }
}

/// `n` records of `T` at `offset` of `buf`, if they are inside it and aligned.
pub fn view<T: Plain>(buf: &[u8], offset: usize, n: usize) -> Option<&[T]> {
    let len = n.checked_mul(std::mem::size_of::<T>())?;
    let bytes = buf.get(offset..offset.checked_add(len)?)?;
    if !(bytes.as_ptr() as usize).is_multiple_of(std::mem::align_of::<T>()) {
        return None;
    }
    // SAFETY: in bounds and aligned (checked); `T: Plain` accepts any bytes.
    Some(unsafe { std::slice::from_raw_parts(bytes.as_ptr().cast(), n) })
}

/// Round up to a multiple of 8.
pub const fn pad8(n: usize) -> usize {
    n.div_ceil(8) * 8
}

/// A writer of consecutive records into a zeroed, 8-aligned buffer.
pub struct Writer<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl<'a> Writer<'a> {
    /// Write from the start of `buf`.
    pub fn new(buf: &'a mut [u8]) -> Self {
        Writer { buf, at: 0 }
    }
    /// Append `v` (then pad to 8); false when it does not fit.
    pub fn put<T: Plain>(&mut self, v: &[T]) -> bool {
        self.put_bytes(bytes_of(v))
    }
    /// Append raw bytes (then pad to 8); false when they do not fit.
    pub fn put_bytes(&mut self, b: &[u8]) -> bool {
        let end = self.at + b.len();
        let Some(dst) = self.buf.get_mut(self.at..end) else {
            return false;
        };
        dst.copy_from_slice(b);
        self.at = pad8(end);
        true
    }
    /// Bytes written so far (padded).
    pub fn len(&self) -> usize {
        self.at
    }
    /// True before the first record.
    pub fn is_empty(&self) -> bool {
        self.at == 0
    }
}

/// Sizes of one task's requests and responses, fixed at spawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Joints.
    pub dof: usize,
    /// Links.
    pub links: usize,
    /// Most contacts.
    pub contacts: usize,
    /// Most obstacles.
    pub obstacles: usize,
    /// Inputs the task uses.
    pub inputs: usize,
    /// Sum of the largest payloads of those inputs (each padded to 8).
    pub input_bytes: usize,
    /// Rows of the task's shape (0 until the child reported it).
    pub max_rows: usize,
}

/// Bytes of a response message the child may write.
pub const MESSAGE_MAX: usize = 1024;

impl Shape {
    /// The largest request.
    pub fn request_max(&self) -> usize {
        std::mem::size_of::<RequestHeader>()
            + 16 * self.dof
            + 96 * self.links
            + 64 * self.contacts
            + 88 * self.obstacles
            + 40 * self.inputs
            + self.input_bytes
    }
    /// The largest response.
    pub fn response_max(&self) -> usize {
        std::mem::size_of::<ResponseHeader>()
            + 8 * (self.max_rows * self.dof + 2 * self.max_rows + self.dof)
            + MESSAGE_MAX
    }
}

/// A request, viewed in place.
#[derive(Clone, Copy, Debug)]
pub struct Request<'a> {
    /// The header.
    pub header: RequestHeader,
    /// What it asks.
    pub kind: Kind,
    /// Joint positions.
    pub q: &'a [f64],
    /// Joint velocities.
    pub qd: &'a [f64],
    /// Link frames.
    pub frames: &'a [PsFrame],
    /// Contacts.
    pub contacts: &'a [PsContact],
    /// Obstacles.
    pub obstacles: &'a [PsObstacle],
    /// Inputs.
    pub inputs: &'a [InputHeader],
    /// The whole message (input bytes are at their offsets in it).
    pub raw: &'a [u8],
}

impl<'a> Request<'a> {
    /// Parse `raw`; `None` if it is not a well-formed request.
    pub fn parse(raw: &'a [u8]) -> Option<Request<'a>> {
        let header = *view::<RequestHeader>(raw, 0, 1)?.first()?;
        if header.magic != MAGIC {
            return None;
        }
        let kind = Kind::from_code(header.kind)?;
        let (dof, links) = (header.dof as usize, header.links as usize);
        let mut at = std::mem::size_of::<RequestHeader>();
        let mut take = |size: usize, n: usize| {
            let here = at;
            at += pad8(size * n);
            here
        };
        let q = view(raw, take(8, dof), dof)?;
        let qd = view(raw, take(8, dof), dof)?;
        let frames = view(raw, take(96, links), links)?;
        let contacts = view(
            raw,
            take(64, header.contacts as usize),
            header.contacts as usize,
        )?;
        let obstacles = view(
            raw,
            take(88, header.obstacles as usize),
            header.obstacles as usize,
        )?;
        let inputs: &[InputHeader] = view(
            raw,
            take(40, header.inputs as usize),
            header.inputs as usize,
        )?;
        for i in inputs {
            raw.get(i.offset as usize..(i.offset as usize).checked_add(i.len as usize)?)?;
        }
        Some(Request {
            header,
            kind,
            q,
            qd,
            frames,
            contacts,
            obstacles,
            inputs,
            raw,
        })
    }

    /// The bytes of input `i`.
    pub fn input_bytes(&self, i: &InputHeader) -> &'a [u8] {
        &self.raw[i.offset as usize..i.offset as usize + i.len as usize]
    }
}

/// A response, viewed in place and checked against the task's shape.
#[derive(Clone, Copy, Debug)]
pub struct Response<'a> {
    /// The header.
    pub header: ResponseHeader,
    /// How the call ended.
    pub outcome: Outcome,
    /// `rows × dof` Jacobian.
    pub jacobian: &'a [f64],
    /// `rows` references.
    pub reference: &'a [f64],
    /// `dof` gradient.
    pub gradient: &'a [f64],
    /// `rows` activations.
    pub activation: &'a [f64],
    /// The plugin's message (may be invalid UTF-8).
    pub message: &'a [u8],
}

impl<'a> Response<'a> {
    /// Parse `raw` for a task of `dof` joints and `max_rows` rows; `None` if
    /// anything is out of shape.
    pub fn parse(raw: &'a [u8], dof: usize, max_rows: usize) -> Option<Response<'a>> {
        let header = *view::<ResponseHeader>(raw, 0, 1)?.first()?;
        if header.magic != MAGIC || header.rows as usize > max_rows {
            return None;
        }
        let outcome = Outcome::from_code(header.outcome)?;
        let rows = header.rows as usize;
        let mut at = std::mem::size_of::<ResponseHeader>();
        let mut take = |n: usize| {
            let here = at;
            at += 8 * n;
            here
        };
        let jacobian = view(raw, take(rows * dof), rows * dof)?;
        let reference = view(raw, take(rows), rows)?;
        let gradient = view(raw, take(dof), dof)?;
        let activation = view(raw, take(rows), rows)?;
        let len = (header.message_len as usize).min(MESSAGE_MAX);
        let message = raw.get(at..at + len)?;
        Some(Response {
            header,
            outcome,
            jacobian,
            reference,
            gradient,
            activation,
            message,
        })
    }
}

/// The iceoryx2 service names of one spawned process.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Services {
    /// Requests, controller → host.
    pub request: String,
    /// Responses, host → controller.
    pub response: String,
    /// The doorbell a request rings.
    pub wake: String,
}

impl Services {
    /// Names under `prefix` (unique per spawned process).
    pub fn under(prefix: &str) -> Services {
        Services {
            request: format!("{prefix}/request"),
            response: format!("{prefix}/response"),
            wake: format!("{prefix}/wake"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn aligned(len: usize) -> Vec<u64> {
        vec![0u64; len.div_ceil(8)]
    }

    fn as_bytes_mut(v: &mut [u64]) -> &mut [u8] {
        // SAFETY: u64 storage viewed as bytes; any byte value is a valid u8.
        unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast(), v.len() * 8) }
    }

    #[test]
    fn a_written_request_parses_back() {
        let shape = Shape {
            dof: 3,
            links: 2,
            contacts: 1,
            obstacles: 1,
            inputs: 1,
            input_bytes: 16,
            max_rows: 0,
        };
        let mut store = aligned(shape.request_max());
        let buf = as_bytes_mut(&mut store);
        let frames = [PsFrame::default(); 2];
        let contact = PsContact {
            link: 1,
            taxels: 4,
            force: 2.5,
            ..Default::default()
        };
        let obstacle = PsObstacle {
            sensor: 3,
            ..Default::default()
        };
        let header = RequestHeader {
            magic: MAGIC,
            kind: Kind::Update as u32,
            serial: 7,
            dof: 3,
            links: 2,
            contacts: 1,
            obstacles: 1,
            inputs: 1,
            ..Default::default()
        };
        let bytes_at = 64 + 48 + 192 + 64 + 88 + 40;
        let mut w = Writer::new(buf);
        assert!(w.put(&[header]));
        assert!(w.put(&[1.0, 2.0, 3.0]));
        assert!(w.put(&[0.1, 0.2, 0.3]));
        assert!(w.put(&frames));
        assert!(w.put(&[contact]));
        assert!(w.put(&[obstacle]));
        assert!(w.put(&[InputHeader {
            kind: 4,
            fresh: 1,
            sequence: 9,
            stamp_ns: 10,
            offset: bytes_at as u64,
            len: 5,
        }]));
        assert!(w.put_bytes(b"hello"));
        let len = w.len();
        assert!(len <= shape.request_max());
        let r = Request::parse(&buf[..len]).expect("parses");
        assert_eq!(r.kind, Kind::Update);
        assert_eq!(r.header.serial, 7);
        assert_eq!(r.qd, [0.1, 0.2, 0.3]);
        assert_eq!(r.contacts, [contact]);
        assert_eq!(r.obstacles, [obstacle]);
        assert_eq!(r.input_bytes(&r.inputs[0]), b"hello");
        // Truncated or corrupted requests are refused, never read past.
        assert!(Request::parse(&buf[..len - 16]).is_none());
        let mut bad = buf[..len].to_vec();
        bad[0] ^= 1;
        assert!(Request::parse(&bad).is_none());
    }

    #[test]
    fn a_response_out_of_shape_is_refused() {
        let (dof, max_rows) = (2, 1);
        let shape = Shape {
            dof,
            links: 0,
            contacts: 0,
            obstacles: 0,
            inputs: 0,
            input_bytes: 0,
            max_rows,
        };
        let mut store = aligned(shape.response_max());
        let buf = as_bytes_mut(&mut store);
        let header = ResponseHeader {
            magic: MAGIC,
            outcome: Outcome::Ok as u32,
            serial: 3,
            rows: 1,
            message_len: 2,
            ..Default::default()
        };
        let mut w = Writer::new(buf);
        w.put(&[header]);
        w.put(&[1.0, 0.0]);
        w.put(&[0.5]);
        w.put(&[0.0, 0.0]);
        w.put(&[1.0]);
        w.put_bytes(b"ok");
        let len = w.len();
        let r = Response::parse(&buf[..len], dof, max_rows).expect("in shape");
        assert_eq!(
            (r.jacobian, r.reference, r.activation),
            (&[1.0, 0.0][..], &[0.5][..], &[1.0][..])
        );
        assert_eq!(r.message, b"ok");
        // More rows than the shape: refused before anything is read.
        assert!(Response::parse(&buf[..len], dof, 0).is_none());
        // A message length that runs past the sample.
        assert!(Response::parse(&buf[..len - 8], dof, max_rows).is_none());
    }
}
