//! priostack's cross-host transport: the engine's [`Subscriber`] and
//! [`Publisher`] over zenoh, for sensor boards (zenoh-pico), a remote robot
//! bridge and monitoring.
//!
//! A zenoh callback runs on zenoh's threads; the cycle thread must neither
//! wait for them nor allocate. [`ZSubscriber`] therefore copies each payload
//! (in zenoh's thread) into one of three preallocated 8-byte-aligned buffers
//! and hands the newest over with one atomic swap (a triple buffer): `poll`
//! is a load and at most one swap, and `current` reads the buffer the cycle
//! owns. Messages too large for the buffers are refused and counted.
//!
//! [`ZPublisher`] writes each message into a preallocated buffer and `put`s
//! it (congestion control Drop, express; priority RealTime for messages up to
//! [`REALTIME_MAX_LEN`]). zenoh's `put` copies the bytes into a buffer of its
//! own, an allocation per message inside zenoh.

use priostack_wire::AlignedBuf;
use priostack_wire::port::{
    Fill, PortInfo, Publisher, RecvError, SendError, Subscriber, SubscriberStats,
};
use std::cell::UnsafeCell;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

const TRANSPORT: &str = "zenoh";

/// Messages up to this length are published with priority RealTime; larger
/// ones (point clouds, logs) with DataHigh so they do not delay sensor data.
pub const REALTIME_MAX_LEN: usize = 64 * 1024;

/// How to open the zenoh session.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ZenohConfig {
    /// A zenoh JSON5 configuration file (e.g. `configs/zenoh/peer.json5`);
    /// the fields below override it.
    pub config_file: Option<PathBuf>,
    /// `"peer"`, `"client"` or `"router"`.
    pub mode: Option<String>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (a router or a peer).
    pub connect: Vec<String>,
    /// Discover peers by UDP multicast (off for deterministic set-ups).
    pub multicast_scouting: bool,
}

/// Why the session could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    /// The configuration file could not be read or parsed.
    #[error("zenoh configuration `{path}`: {message}")]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// zenoh's reason.
        message: String,
    },
    /// An override was refused.
    #[error("zenoh configuration key `{key}` = {value}: {message}")]
    ConfigKey {
        /// The key.
        key: &'static str,
        /// The value given.
        value: String,
        /// zenoh's reason.
        message: String,
    },
    /// The session did not open (endpoint in use, router unreachable, ...).
    #[error("zenoh session (mode {mode}, listen {listen:?}, connect {connect:?}): {message}")]
    Open {
        /// Mode asked for.
        mode: String,
        /// Listen endpoints.
        listen: Vec<String>,
        /// Connect endpoints.
        connect: Vec<String>,
        /// zenoh's reason.
        message: String,
    },
    /// A subscriber or publisher could not be declared.
    #[error("zenoh key `{key}`: cannot declare the {what}: {message}")]
    Declare {
        /// The key expression.
        key: String,
        /// "subscriber" / "publisher".
        what: &'static str,
        /// zenoh's reason.
        message: String,
    },
}

fn json_list(v: &[String]) -> String {
    let quoted: Vec<String> = v.iter().map(|s| json_string(s)).collect();
    format!("[{}]", quoted.join(","))
}

fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The zenoh configuration `cfg` describes.
pub fn zenoh_config(cfg: &ZenohConfig) -> Result<zenoh::Config, ZenohError> {
    let mut z = match &cfg.config_file {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| ZenohError::ConfigFile {
            path: path.clone(),
            message: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    // Our publishers drop rather than block (`ZPublisher::open`), and zenoh
    // drops a message that finds its priority's queue full for 1 ms. Its
    // default queue is 2 batches: a burst of a few frames (a sensor
    // catching up after a stall of its host, a busy 2-core machine) then
    // loses its newest frame, which a subscriber of latest values must
    // never miss. 16 batches (zenoh's maximum, allocated lazily) absorb
    // such bursts; a configuration file that sets other sizes keeps them.
    let small_queues: Vec<&'static str> = [
        "transport/link/tx/queue/size/real_time",
        "transport/link/tx/queue/size/data_high",
    ]
    .into_iter()
    .filter(|key| z.get_json(key).is_ok_and(|v| v == "2"))
    .collect();
    let mut set = |key: &'static str, value: String| {
        z.insert_json5(key, &value)
            .map_err(|e| ZenohError::ConfigKey {
                key,
                value: value.clone(),
                message: e.to_string(),
            })
    };
    if let Some(mode) = &cfg.mode {
        set("mode", json_string(mode))?;
    }
    if !cfg.listen.is_empty() {
        set("listen/endpoints", json_list(&cfg.listen))?;
    }
    if !cfg.connect.is_empty() {
        set("connect/endpoints", json_list(&cfg.connect))?;
    }
    set(
        "scouting/multicast/enabled",
        cfg.multicast_scouting.to_string(),
    )?;
    for key in small_queues {
        set(key, "16".to_owned())?;
    }
    Ok(z)
}

/// Two peer sessions of this process connected over TCP on a free loopback
/// port: the first listens, the second connects (for tests and benches).
pub fn loopback_pair() -> Result<(zenoh::Session, zenoh::Session), ZenohError> {
    let (listening, connecting, _) = loopback_pair_with_endpoint()?;
    Ok((listening, connecting))
}

/// [`loopback_pair`], and the endpoint the first session listens on (for a
/// third party, another process for example, to connect to).
pub fn loopback_pair_with_endpoint() -> Result<(zenoh::Session, zenoh::Session, String), ZenohError>
{
    // The OS picks the port; zenoh reports its own locators only through
    // its unstable API.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| ZenohError::Open {
            mode: "peer".into(),
            listen: vec![],
            connect: vec![],
            message: format!("no free loopback port: {e}"),
        })?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let listening = open_session(&ZenohConfig {
        mode: Some("peer".into()),
        listen: vec![endpoint.clone()],
        ..ZenohConfig::default()
    })?;
    let connecting = open_session(&ZenohConfig {
        mode: Some("peer".into()),
        connect: vec![endpoint.clone()],
        ..ZenohConfig::default()
    })?;
    Ok((listening, connecting, endpoint))
}

/// Open a zenoh session as `cfg` says (blocking until it is up).
pub fn open_session(cfg: &ZenohConfig) -> Result<zenoh::Session, ZenohError> {
    let z = zenoh_config(cfg)?;
    zenoh::open(z).wait().map_err(|e| ZenohError::Open {
        mode: cfg.mode.clone().unwrap_or_else(|| "default".into()),
        listen: cfg.listen.clone(),
        connect: cfg.connect.clone(),
        message: e.to_string(),
    })
}

/// Bit of `Handoff::back` set when the buffer there holds a message the
/// reader has not taken yet.
const FRESH: u8 = 4;
const INDEX: u8 = 3;

/// One buffer of the triple buffer.
struct Slot {
    buf: UnsafeCell<AlignedBuf>,
}

/// Three buffers: one the writer (zenoh's callback) fills, one the reader
/// (the cycle) reads, and the newest finished one in between (`back`).
struct Handoff {
    slots: [Slot; 3],
    back: AtomicU8,
    received: AtomicU64,
    overwritten: AtomicU64,
    refused: AtomicU64,
}

// SAFETY: the slots are only accessed through the triple-buffer protocol:
// the writer touches only the slot whose index it owns, the reader only the
// one it owns, and ownership of the third changes hands through the atomic
// swap of `back` (AcqRel), which also publishes the slot's contents. There
// is one writer (`LatestWriter` is not `Clone` and `write` takes `&mut`).
unsafe impl Sync for Handoff {}

/// The writing half of a triple buffer (lives in a zenoh callback).
pub struct LatestWriter {
    handoff: Arc<Handoff>,
    write: u8,
}

/// The reading half of a triple buffer (owned by a [`Subscriber`]): the
/// newest finished message, taken without waiting or allocating.
pub struct LatestReader {
    handoff: Arc<Handoff>,
    read: u8,
    has: bool,
}

/// A triple buffer of three preallocated 8-byte-aligned buffers of
/// `capacity` bytes: what a callback subscriber hands the cycle through.
/// `priostack-ros2` decodes into the same buffers.
pub fn latest(capacity: usize) -> (LatestWriter, LatestReader) {
    let slot = || Slot {
        buf: UnsafeCell::new(AlignedBuf::with_capacity(capacity)),
    };
    let handoff = Arc::new(Handoff {
        slots: [slot(), slot(), slot()],
        // Writer starts with 0, reader with 1, the middle is 2.
        back: AtomicU8::new(2),
        received: AtomicU64::new(0),
        overwritten: AtomicU64::new(0),
        refused: AtomicU64::new(0),
    });
    (
        LatestWriter {
            handoff: handoff.clone(),
            write: 0,
        },
        LatestReader {
            handoff,
            read: 1,
            has: false,
        },
    )
}

impl LatestWriter {
    /// Count one message taken off the transport and let `fill` write it
    /// into the writer's buffer (its whole capacity): `Some(len)` hands the
    /// first `len` bytes to the reader, `None` refuses the message (counted;
    /// the reader keeps what it had).
    pub fn write(&mut self, fill: impl FnOnce(&mut [u8]) -> Option<usize>) -> bool {
        let h = &self.handoff;
        h.received.fetch_add(1, Ordering::Relaxed);
        // SAFETY: slot `write` is owned by this writer (see `Handoff`).
        let buf = unsafe { &mut *h.slots[usize::from(self.write)].buf.get() };
        let Some(len) = fill(buf.spare()) else {
            h.refused.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        buf.set_len(len);
        let old = h.back.swap(self.write | FRESH, Ordering::AcqRel);
        if old & FRESH != 0 {
            h.overwritten.fetch_add(1, Ordering::Relaxed);
        }
        self.write = old & INDEX;
        true
    }
}

impl LatestReader {
    /// Take the newest finished message, if one arrived since the last call.
    pub fn poll(&mut self) -> bool {
        if self.handoff.back.load(Ordering::Relaxed) & FRESH == 0 {
            return false;
        }
        // Only the writer sets FRESH and only this reader clears it, so the
        // swapped-out value is the fresh buffer.
        let old = self.handoff.back.swap(self.read, Ordering::AcqRel);
        self.read = old & INDEX;
        self.has = true;
        true
    }

    /// The message taken by the last successful [`LatestReader::poll`].
    pub fn current(&self) -> Option<&[u8]> {
        if !self.has {
            return None;
        }
        // SAFETY: slot `read` is owned by this reader until the next `poll`
        // (which needs `&mut self`); the writer never touches it meanwhile.
        let buf = unsafe { &*self.handoff.slots[usize::from(self.read)].buf.get() };
        Some(buf.as_bytes())
    }

    /// Received, overwritten and refused counts.
    pub fn stats(&self) -> SubscriberStats {
        SubscriberStats {
            received: self.handoff.received.load(Ordering::Relaxed),
            overwritten: self.handoff.overwritten.load(Ordering::Relaxed),
            refused: self.handoff.refused.load(Ordering::Relaxed),
        }
    }
}

/// Subscribing end of a zenoh key.
pub struct ZSubscriber {
    topic: String,
    latest: LatestReader,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl ZSubscriber {
    /// Subscribe to `key` for messages of up to `max_len` bytes (longer ones
    /// are refused and counted).
    pub fn open(
        session: &zenoh::Session,
        key: &str,
        max_len: usize,
    ) -> Result<ZSubscriber, ZenohError> {
        let (mut writer, latest) = latest(max_len);
        let sub = session
            .declare_subscriber(key.to_owned())
            .callback_mut(move |sample: zenoh::sample::Sample| {
                let payload = sample.payload();
                writer.write(|dst| {
                    let len = payload.len();
                    if len > max_len {
                        return None;
                    }
                    let mut at = 0;
                    // Usually one slice; a fragmented message has several.
                    for s in payload.slices() {
                        dst[at..at + s.len()].copy_from_slice(s);
                        at += s.len();
                    }
                    Some(len)
                });
            })
            .wait()
            .map_err(|e| ZenohError::Declare {
                key: key.to_owned(),
                what: "subscriber",
                message: e.to_string(),
            })?;
        Ok(ZSubscriber {
            topic: key.to_owned(),
            latest,
            _sub: sub,
        })
    }
}

impl Subscriber for ZSubscriber {
    fn poll(&mut self) -> Result<bool, RecvError> {
        Ok(self.latest.poll())
    }

    fn current(&self) -> Option<&[u8]> {
        self.latest.current()
    }

    fn stats(&self) -> SubscriberStats {
        self.latest.stats()
    }

    fn topic(&self) -> &str {
        &self.topic
    }
}

/// Publishing end of a zenoh key.
pub struct ZPublisher {
    info: PortInfo,
    buf: AlignedBuf,
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl ZPublisher {
    /// Publish on `key` messages of up to `max_len` bytes.
    pub fn open(
        session: &zenoh::Session,
        key: &str,
        max_len: usize,
    ) -> Result<ZPublisher, ZenohError> {
        let priority = if max_len <= REALTIME_MAX_LEN {
            Priority::RealTime
        } else {
            Priority::DataHigh
        };
        let publisher = session
            .declare_publisher(key.to_owned())
            // A late sample is worthless: drop rather than block the cycle.
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .priority(priority)
            .wait()
            .map_err(|e| ZenohError::Declare {
                key: key.to_owned(),
                what: "publisher",
                message: e.to_string(),
            })?;
        Ok(ZPublisher {
            info: PortInfo::new(TRANSPORT, key, max_len),
            buf: AlignedBuf::with_capacity(max_len),
            publisher,
        })
    }

    /// Whether a subscriber is known to match this publisher.
    pub fn matched(&self) -> bool {
        self.publisher
            .matching_status()
            .wait()
            .map(|s| s.matching())
            .unwrap_or(false)
    }
}

impl Publisher for ZPublisher {
    fn send_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError> {
        let msg = self.buf.fill_with(len, fill);
        self.publisher
            .put(msg)
            .wait()
            .map_err(|e| self.info.error(e.to_string()))
    }

    fn info(&self) -> &PortInfo {
        &self.info
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_overrides_are_applied() {
        let cfg = ZenohConfig {
            mode: Some("client".into()),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec![],
            ..ZenohConfig::default()
        };
        let z = zenoh_config(&cfg).unwrap();
        assert_eq!(z.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(
            z.get_json("connect/endpoints").unwrap(),
            "[\"tcp/127.0.0.1:7447\"]"
        );
        assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
    }

    #[test]
    fn bad_mode_names_the_key() {
        let cfg = ZenohConfig {
            mode: Some("satellite".into()),
            ..ZenohConfig::default()
        };
        let e = zenoh_config(&cfg).unwrap_err().to_string();
        assert!(e.contains("`mode`") && e.contains("satellite"), "{e}");
    }

    #[test]
    fn shipped_configs_parse() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/zenoh");
        for (file, mode) in [("peer.json5", "\"peer\""), ("client.json5", "\"client\"")] {
            let cfg = ZenohConfig {
                config_file: Some(root.join(file)),
                ..ZenohConfig::default()
            };
            let z = zenoh_config(&cfg).unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(z.get_json("mode").unwrap(), mode, "{file}");
        }
    }

    #[test]
    fn json_strings_are_escaped() {
        assert_eq!(json_string("a\"b\\c"), "\"a\\\"b\\\\c\"");
        assert_eq!(json_list(&["x".into(), "y".into()]), "[\"x\",\"y\"]");
    }
}
