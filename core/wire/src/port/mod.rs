//! The engine's view of a transport: a [`Subscriber`] that hands out the
//! latest message of a topic as borrowed bytes, and a [`Publisher`] that
//! writes messages. `transports/iceoryx2` and `transports/zenoh` implement
//! both; [`InputPort`] turns any subscriber into the [`InputSample`]s the
//! control cycle reads, decoding in place (for iceoryx2 the bytes a plugin sees
//! are the shared-memory sample itself).
//!
//! Semantics every implementation follows (checked by the one conformance
//! suite in `transports/conformance`):
//! - **latest sample**: [`Subscriber::poll`] takes everything queued off the
//!   transport, keeps the newest message and drops (and counts) older ones;
//!   [`Subscriber::current`] returns that message until a newer one arrives;
//! - **never blocks**, never allocates on the caller's thread once running;
//! - **late joiner**: a subscriber created after messages were published gets
//!   either the newest of them or only later ones, never an older one;
//! - **publisher restart**: a publisher that goes away and comes back (new
//!   [`Header::publisher`] id, sequences from 1) is picked up without
//!   re-creating the subscriber.

use crate as wire;
use crate::{DecodeError, Header, Message, MsgType};

pub mod local;

/// The payload of one sample, borrowed from wherever it arrived (the
/// simulator's buffers, or a transport's receive buffer / shared memory).
#[derive(Clone, Copy, Debug)]
pub enum SampleData<'a> {
    /// Raw taxel values, one per taxel in calibration order.
    Tactile(&'a [u16]),
    /// ToF zones, sensor-major, as in the calibration.
    Tof {
        /// Distances, mm.
        distance_mm: &'a [u16],
        /// Per-zone status.
        status: &'a [u8],
    },
    /// Anything else.
    Bytes(&'a [u8]),
}

/// The latest sample of one input.
#[derive(Clone, Copy, Debug)]
pub struct InputSample<'a> {
    /// Publisher's sequence number (strictly increasing for new samples).
    pub sequence: u64,
    /// Acquisition time, seconds, on the runtime's clock.
    pub stamp: f64,
    /// The payload.
    pub data: SampleData<'a>,
}

/// Counters of a subscriber.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SubscriberStats {
    /// Messages taken off the transport.
    pub received: u64,
    /// Messages replaced by a newer one before anyone read them.
    pub overwritten: u64,
    /// Messages the transport refused (too large for the buffer, ...).
    pub refused: u64,
}

/// Why receiving failed.
#[derive(Debug, thiserror::Error)]
pub enum RecvError {
    /// The transport reported an error (connection lost, shared memory gone).
    #[error("{transport} topic `{topic}`: {message}")]
    Transport {
        /// "iceoryx2" / "zenoh".
        transport: &'static str,
        /// Topic.
        topic: String,
        /// The transport's message.
        message: String,
    },
}

/// Why publishing failed.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// The message is larger than the publisher was created for.
    #[error(
        "{transport} topic `{topic}`: message of {len} bytes exceeds the {max} bytes the publisher was opened with"
    )]
    TooLarge {
        /// "iceoryx2" / "zenoh".
        transport: &'static str,
        /// Topic.
        topic: String,
        /// Message length.
        len: usize,
        /// Publisher's maximum.
        max: usize,
    },
    /// The transport reported an error.
    #[error("{transport} topic `{topic}`: {message}")]
    Transport {
        /// "iceoryx2" / "zenoh".
        transport: &'static str,
        /// Topic.
        topic: String,
        /// The transport's message.
        message: String,
    },
}

/// The receiving end of one topic.
pub trait Subscriber: Send {
    /// Take what is queued on the transport, keeping only the newest message.
    /// Returns whether a new message arrived. Never blocks.
    fn poll(&mut self) -> Result<bool, RecvError>;
    /// The newest message received so far (8-byte aligned, whole message with
    /// header), or `None` before the first.
    fn current(&self) -> Option<&[u8]>;
    /// Counters.
    fn stats(&self) -> SubscriberStats;
    /// The topic name, for messages.
    fn topic(&self) -> &str;
    /// Why the transport last refused a message (counted in
    /// [`SubscriberStats::refused`]), for start-up diagnostics; not for the
    /// cycle (it may allocate). Transports whose only refusal is the size
    /// have nothing to add.
    fn last_refusal(&self) -> Option<String> {
        None
    }
}

/// What a publisher was opened as: its transport, topic and largest
/// message. Every [`Publisher`] keeps one and answers its name, size check
/// and errors from it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PortInfo {
    /// The transport's name, for messages (`"iceoryx2"`, `"zenoh"`, ...).
    pub transport: &'static str,
    /// The topic.
    pub topic: String,
    /// Largest message, bytes.
    pub max_len: usize,
}

impl PortInfo {
    /// The port on `topic` of `transport`, for messages up to `max_len` bytes.
    pub fn new(transport: &'static str, topic: &str, max_len: usize) -> PortInfo {
        PortInfo {
            transport,
            topic: topic.to_owned(),
            max_len,
        }
    }

    /// [`SendError::TooLarge`] when a message of `len` bytes does not fit.
    pub fn check_len(&self, len: usize) -> Result<(), SendError> {
        if len > self.max_len {
            return Err(SendError::TooLarge {
                transport: self.transport,
                topic: self.topic.clone(),
                len,
                max: self.max_len,
            });
        }
        Ok(())
    }

    /// A transport error of this port, with the transport's own message.
    pub fn error(&self, message: impl Into<String>) -> SendError {
        SendError::Transport {
            transport: self.transport,
            topic: self.topic.clone(),
            message: message.into(),
        }
    }
}

/// What a publisher's caller writes a message with: the buffer is the
/// transport's (for iceoryx2, the shared-memory sample itself).
pub type Fill<'a> = &'a mut dyn FnMut(&mut [u8]);

/// The sending end of one topic. A transport implements
/// [`Publisher::send_with`] (and [`Publisher::send`] where it can do better
/// than a fill) and [`Publisher::info`]; callers use [`Publisher::publish_with`]
/// and [`Publisher::publish`], which check the size first.
pub trait Publisher: Send {
    /// Publish a message of `len` bytes written by `fill`; refused with
    /// [`SendError::TooLarge`] before anything is loaned or filled when it
    /// does not fit.
    fn publish_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError> {
        self.check_len(len)?;
        self.send_with(len, fill)
    }

    /// Publish a finished message (size checked likewise).
    fn publish(&mut self, msg: &[u8]) -> Result<(), SendError> {
        self.check_len(msg.len())?;
        self.send(msg)
    }

    /// The transport's part of [`Publisher::publish_with`]: `len` fits.
    fn send_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError>;

    /// The transport's part of [`Publisher::publish`]: `msg` fits. By
    /// default a fill that copies it.
    fn send(&mut self, msg: &[u8]) -> Result<(), SendError> {
        self.send_with(msg.len(), &mut |buf| buf.copy_from_slice(msg))
    }

    /// What this publisher was opened as.
    fn info(&self) -> &PortInfo;

    /// The topic name, for messages.
    fn topic(&self) -> &str {
        &self.info().topic
    }

    /// [`SendError::TooLarge`] when a message of `len` bytes exceeds what
    /// the publisher was opened for.
    fn check_len(&self, len: usize) -> Result<(), SendError> {
        self.info().check_len(len)
    }
}

/// Maps a publisher's per-run sequence numbers onto one strictly increasing
/// sequence, so that a restarted publisher (new id, sequences from 1) is not
/// taken for a replay by the cycle's order check.
#[derive(Clone, Copy, Debug, Default)]
pub struct SequenceMap {
    publisher: Option<u32>,
    offset: u64,
    last: u64,
}

impl SequenceMap {
    /// The continuous sequence for `header`.
    pub fn map(&mut self, header: &Header) -> u64 {
        match self.publisher {
            // The first run keeps its own numbers (easier to read in logs).
            None => self.offset = 0,
            // A new run starts just after everything seen so far.
            Some(p) if p != header.publisher => {
                self.offset = self.last.wrapping_sub(header.sequence).wrapping_add(1);
            }
            Some(_) => {}
        }
        self.publisher = Some(header.publisher);
        let s = header.sequence.wrapping_add(self.offset);
        if s > self.last {
            self.last = s;
        }
        s
    }

    /// The last publisher run seen.
    pub fn publisher(&self) -> Option<u32> {
        self.publisher
    }
}

/// Counters of an [`InputPort`], on top of the subscriber's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PortStats {
    /// The subscriber's counters.
    pub transport: SubscriberStats,
    /// Messages that failed to decode as the input's type.
    pub undecodable: u64,
    /// Transport errors.
    pub errors: u64,
    /// Messages delivered again (same publisher run and sequence): discarded.
    pub duplicates: u64,
}

/// One stack input over a real transport: polls the subscriber, decodes in
/// place and keeps the current [`InputSample`].
pub struct InputPort {
    sub: Box<dyn Subscriber>,
    expect: MsgType,
    epoch_ns: u64,
    seq: SequenceMap,
    current: Option<Current>,
    last_error: Option<DecodeError>,
    last_raw: Option<(u32, u64)>,
    stats: PortStats,
}

#[derive(Clone, Copy, Debug)]
struct Current {
    sequence: u64,
    stamp: f64,
}

impl InputPort {
    /// Wrap `sub`, expecting messages of type `expect`; stamps are expressed
    /// in seconds since `epoch_ns` (the runtime's clock origin).
    pub fn new(sub: Box<dyn Subscriber>, expect: MsgType, epoch_ns: u64) -> InputPort {
        InputPort {
            sub,
            expect,
            epoch_ns,
            seq: SequenceMap::default(),
            current: None,
            last_error: None,
            last_raw: None,
            stats: PortStats::default(),
        }
    }

    /// Take the newest message off the transport. Refused messages leave the
    /// previous sample in place and are reported by [`InputPort::last_error`].
    pub fn poll(&mut self) {
        match self.sub.poll() {
            Ok(true) => {}
            Ok(false) => return,
            Err(_) => {
                self.stats.errors += 1;
                return;
            }
        }
        let Some(bytes) = self.sub.current() else {
            return;
        };
        match wire::decode(bytes, self.expect) {
            Ok((h, _)) => {
                if self.last_raw == Some((h.publisher, h.sequence)) {
                    // poll() said a message arrived: a re-delivery of the current one.
                    self.stats.duplicates += 1;
                    return;
                }
                self.last_raw = Some((h.publisher, h.sequence));
                let sequence = self.seq.map(&h);
                let stamp = (h.stamp_ns as i128 - self.epoch_ns as i128) as f64 * 1e-9;
                self.current = Some(Current { sequence, stamp });
            }
            Err(e) => {
                let raw = wire::header(bytes).ok().map(|h| (h.publisher, h.sequence));
                if raw.is_none() || raw != self.last_raw {
                    self.stats.undecodable += 1;
                    self.last_raw = raw;
                }
                self.last_error = Some(e);
                self.current = None;
            }
        }
    }

    /// The current sample, borrowing the transport's buffer (shared memory for
    /// iceoryx2): `None` before the first valid message.
    pub fn sample(&self) -> Option<InputSample<'_>> {
        let cur = self.current?;
        // `poll` decoded these bytes already; decoding again only re-reads the
        // header (no copy) and keeps this borrow tied to the subscriber.
        let bytes = self.sub.current()?;
        let (_, msg) = wire::decode(bytes, self.expect).ok()?;
        let data = match msg {
            Message::Tactile { raw } => SampleData::Tactile(raw),
            Message::Tof {
                distance_mm,
                status,
                ..
            } => SampleData::Tof {
                distance_mm,
                status,
            },
            Message::Bytes(b) => SampleData::Bytes(b),
            // State and commands are read by the loop, not by perception.
            Message::JointState { .. } | Message::JointCommand { .. } => SampleData::Bytes(bytes),
        };
        Some(InputSample {
            sequence: cur.sequence,
            stamp: cur.stamp,
            data,
        })
    }

    /// The bytes of the current message, if any.
    pub fn peek(&self) -> Option<&[u8]> {
        self.current?;
        self.sub.current()
    }

    /// Why the transport last refused a message ([`Subscriber::last_refusal`]).
    pub fn last_refusal(&self) -> Option<String> {
        self.sub.last_refusal()
    }

    /// Why the last refused message was refused.
    pub fn last_error(&self) -> Option<&DecodeError> {
        self.last_error.as_ref()
    }

    /// Counters.
    pub fn stats(&self) -> PortStats {
        PortStats {
            transport: self.sub.stats(),
            ..self.stats
        }
    }

    /// The topic.
    pub fn topic(&self) -> &str {
        self.sub.topic()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AlignedBuf, Stamper};

    fn send_tactile(p: &mut dyn Publisher, s: &mut Stamper, stamp_ns: u64, raw: &[u16]) {
        let mut b = AlignedBuf::with_capacity(wire::tactile_len(raw.len()));
        let n = s.tactile(b.spare(), stamp_ns, raw).unwrap();
        b.set_len(n);
        p.publish(b.as_bytes()).unwrap();
    }

    #[test]
    fn port_decodes_in_place_and_keeps_the_latest() {
        let (mut p, sub) = local::topic("t", 256, 8);
        let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 1_000_000_000);
        assert!(port.sample().is_none());
        let mut s = Stamper::new(9);
        send_tactile(&mut p, &mut s, 1_500_000_000, &[1, 2]);
        send_tactile(&mut p, &mut s, 1_600_000_000, &[3, 4]);
        port.poll();
        let x = port.sample().unwrap();
        assert_eq!(x.sequence, 2);
        assert!((x.stamp - 0.6).abs() < 1e-12);
        let SampleData::Tactile(raw) = x.data else {
            panic!("not tactile")
        };
        assert_eq!(raw, &[3, 4]);
        // The slice is inside the subscriber's buffer: no copy on the way.
        let whole = port.peek().unwrap();
        assert_eq!(raw.as_ptr() as usize, whole.as_ptr() as usize + 40);
        assert_eq!(port.stats().transport.overwritten, 1);
        // Nothing new: the same sample again.
        port.poll();
        assert_eq!(port.sample().unwrap().sequence, 2);
    }

    #[test]
    fn restarted_publisher_continues_the_sequence() {
        let (mut p, sub) = local::topic("t", 256, 8);
        let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
        let mut a = Stamper::new(1);
        for k in 0..5 {
            send_tactile(&mut p, &mut a, 10 + k, &[1]);
        }
        port.poll();
        let before = port.sample().unwrap().sequence;
        let mut b = Stamper::new(2);
        send_tactile(&mut p, &mut b, 100, &[2]);
        port.poll();
        let after = port.sample().unwrap().sequence;
        assert!(after > before, "{after} after {before}");
        send_tactile(&mut p, &mut b, 101, &[2]);
        port.poll();
        assert_eq!(port.sample().unwrap().sequence, after + 1);
    }

    #[test]
    fn wrong_type_is_refused_and_counted_once() {
        let (mut p, sub) = local::topic("t", 256, 8);
        let mut port = InputPort::new(Box::new(sub), MsgType::Tof, 0);
        let mut s = Stamper::new(1);
        send_tactile(&mut p, &mut s, 1, &[1, 2, 3]);
        port.poll();
        port.poll();
        assert!(port.sample().is_none());
        assert_eq!(port.stats().undecodable, 1);
        assert_eq!(
            port.last_error().unwrap().to_string(),
            "message type tactile on a topic that carries tof"
        );
    }

    #[test]
    fn oversized_messages_are_refused_by_the_publisher() {
        let (mut p, _sub) = local::topic("t", 16, 1);
        assert!(matches!(
            p.publish(&[0; 17]),
            Err(SendError::TooLarge {
                len: 17,
                max: 16,
                ..
            })
        ));
    }
}
