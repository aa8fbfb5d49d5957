//! priostack on a ROS 2 graph: the engine's [`Subscriber`] and
//! [`Publisher`] over zenoh, wire-compatible with `rmw_zenoh_cpp` (ROS 2
//! Jazzy and Kilted), so that a controller joins the robot's ROS 2 system
//! with no bridge node and no ROS installation. `docs/ROS2.md` is the
//! user's page and says where each fact about rmw_zenoh comes from; the
//! modules implement them:
//!
//! - data key expressions `<domain>/<topic>/<dds type>/<RIHS01 hash>`
//!   ([`names`], [`typehash`]);
//! - CDR payloads with the encapsulation header ([`cdr`], [`msgs`]);
//! - the attachment on every sample ([`attachment`]);
//! - liveliness tokens that make `ros2 node list` / `ros2 topic list` show
//!   the node and its topics ([`Ros2Node`]).
//!
//! A subscriber decodes each ROS message in zenoh's callback thread straight
//! into priostack's wire format (a joint state mapped by joint name onto the
//! URDF chain), into the same preallocated triple buffer as the zenoh
//! transport (`priostack_zenoh::latest`): the cycle sees an ordinary input.
//! A refused message (wrong type hash, malformed CDR, a missing joint, NaN,
//! no attachment) is counted in [`SubscriberStats::refused`], reported with
//! the topic on stderr (the first of each run of refusals, then every
//! power of ten) and kept for [`Subscriber::last_refusal`]; the input then
//! goes stale as any silent input does, so the cycle never waits for it.

pub mod attachment;
pub mod cdr;
pub mod msgs;
pub use priostack_wire::ros2_names as names;
pub mod typehash;

use attachment::{Attachment, AttachmentError, AttachmentFormat, run_id};
use msgs::{JointStateDecoder, MsgError, Origin, RosMsg, Stamps};
use names::NameError;
use priostack_wire::port::{
    Fill, PortInfo, Publisher, RecvError, SendError, Subscriber, SubscriberStats,
};
use priostack_wire::{self as wire, AlignedBuf, COMMAND_FLAG_STOPPING, Message, MsgType};
use priostack_zenoh::{LatestReader, ZenohConfig, ZenohError};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

const TRANSPORT: &str = "ros2";

/// rmw_zenoh's router (`ros2 run rmw_zenoh_cpp rmw_zenohd`) listens here.
pub const DEFAULT_ROUTER: &str = "tcp/127.0.0.1:7447";

/// Commands between two republications of an unchanged stop flag.
pub const STOP_FLAG_EVERY: u64 = 100;

/// How to join the ROS 2 graph.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ros2Config {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// zenoh session mode: `"client"` (through the router) or `"peer"`
    /// (what ROS nodes themselves use: router for discovery, then direct).
    pub mode: String,
    /// Endpoints to connect to: the router.
    pub connect: Vec<String>,
    /// Endpoints to listen on (peer mode).
    pub listen: Vec<String>,
    /// A zenoh JSON5 file the fields above override (e.g. TLS settings).
    pub zenoh_config: Option<PathBuf>,
    /// The node's name in the graph.
    pub node: String,
    /// The node's namespace (`""` = root); relative topics go under it.
    pub namespace: String,
    /// Attachment layout written (the subscriber reads both).
    pub attachment: AttachmentFormat,
    /// Which time an input's samples are stamped with.
    pub stamps: Stamps,
}

impl Default for Ros2Config {
    fn default() -> Ros2Config {
        Ros2Config {
            domain_id: 0,
            mode: "client".into(),
            connect: vec![DEFAULT_ROUTER.into()],
            listen: vec![],
            zenoh_config: None,
            node: "priostack".into(),
            namespace: String::new(),
            attachment: AttachmentFormat::Current,
            stamps: Stamps::Header,
        }
    }
}

/// Why a ROS 2 port could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    /// A node, namespace or topic name.
    #[error(transparent)]
    Name(#[from] NameError),
    /// The zenoh session.
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    /// zenoh refused a declaration.
    #[error("ROS 2 topic `{topic}`: cannot declare the {what}: {message}")]
    Declare {
        /// The topic.
        topic: String,
        /// "subscriber", "publisher", "liveliness token".
        what: &'static str,
        /// zenoh's reason.
        message: String,
    },
    /// A priostack message type that has no ROS 2 form in this direction.
    #[error("ROS 2 topic `{topic}`: {why}")]
    Unsupported {
        /// The topic.
        topic: String,
        /// Why.
        why: String,
    },
}

/// A QoS profile as rmw_zenoh encodes it in liveliness tokens:
/// `reliability:durability:history,depth:deadline:lifespan:liveliness`, every
/// value written out (an empty field would take the reader's default, which
/// differs between rmw_zenoh versions).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// RELIABLE (else BEST_EFFORT).
    pub reliable: bool,
    /// KEEP_LAST depth.
    pub depth: u32,
}

impl Qos {
    /// Sensor inputs: only the newest sample matters.
    pub const SENSOR: Qos = Qos {
        reliable: false,
        depth: 1,
    };
    /// Commands and monitoring: what ros2_control's command subscription
    /// (SystemDefaults → RELIABLE, VOLATILE) matches.
    pub const COMMAND: Qos = Qos {
        reliable: true,
        depth: 1,
    };

    /// The token's QoS part (VOLATILE, KEEP_LAST, infinite deadline,
    /// lifespan and lease, AUTOMATIC liveliness).
    pub fn token(self) -> String {
        let rel = if self.reliable { 1 } else { 2 };
        format!("{rel}:2:1,{}:,:,:,,", self.depth)
    }
}

struct NodeInner {
    session: zenoh::Session,
    domain: u32,
    zid: String,
    node_id: u32,
    next_entity: AtomicU32,
    namespace: String,
    name: String,
    format: AttachmentFormat,
    stamps: Stamps,
    _token: zenoh::liveliness::LivelinessToken,
}

/// rmw_zenoh's data key expression of the fully qualified topic `fq_topic`
/// carrying `msg` in `domain`.
pub fn data_key(domain: u32, fq_topic: &str, msg: RosMsg) -> String {
    let d = msg.desc();
    format!(
        "{domain}/{}/{}/{}",
        names::key_part(fq_topic),
        d.dds_name(),
        d.rihs01()
    )
}

/// A ROS 2 node in the graph: one zenoh session and its `NN` liveliness
/// token; every port declares its own `MP`/`MS` token under it. Cheap to
/// clone.
#[derive(Clone)]
pub struct Ros2Node {
    inner: Arc<NodeInner>,
}

/// One declared endpoint: its liveliness token and GID.
struct Endpoint {
    topic: String,
    key: String,
    gid: [u8; attachment::GID_LEN],
    _token: zenoh::liveliness::LivelinessToken,
}

impl Ros2Node {
    /// Open a session as `cfg` says and declare the node.
    pub fn open(cfg: &Ros2Config) -> Result<Ros2Node, Ros2Error> {
        let session = priostack_zenoh::open_session(&ZenohConfig {
            config_file: cfg.zenoh_config.clone(),
            mode: Some(cfg.mode.clone()),
            listen: cfg.listen.clone(),
            connect: cfg.connect.clone(),
            multicast_scouting: false,
        })?;
        Ros2Node::with_session(session, cfg)
    }

    /// Declare the node on an open session.
    pub fn with_session(session: zenoh::Session, cfg: &Ros2Config) -> Result<Ros2Node, Ros2Error> {
        let name = names::node_name(&cfg.node)?.to_owned();
        let namespace = names::namespace(&cfg.namespace)?;
        let zid = session.zid().to_string();
        let node_id = 0;
        let key = format!(
            "@ros2_lv/{}/{zid}/{node_id}/{node_id}/NN/%/{}/{name}",
            cfg.domain_id,
            names::mangle(&namespace)
        );
        let token = session
            .liveliness()
            .declare_token(key)
            .wait()
            .map_err(|e| Ros2Error::Declare {
                topic: String::new(),
                what: "node liveliness token",
                message: e.to_string(),
            })?;
        Ok(Ros2Node {
            inner: Arc::new(NodeInner {
                session,
                domain: cfg.domain_id,
                zid,
                node_id,
                next_entity: AtomicU32::new(node_id + 1),
                namespace,
                name,
                format: cfg.attachment,
                stamps: cfg.stamps,
                _token: token,
            }),
        })
    }

    /// The zenoh session (monitoring can share it).
    pub fn session(&self) -> &zenoh::Session {
        &self.inner.session
    }

    /// The fully qualified name of `topic` for this node.
    pub fn resolve(&self, topic: &str) -> Result<String, NameError> {
        names::fully_qualified(topic, &self.inner.namespace)
    }

    /// The data key expression of `topic` carrying `msg`.
    pub fn data_key(&self, fq_topic: &str, msg: RosMsg) -> String {
        data_key(self.inner.domain, fq_topic, msg)
    }

    /// The liveliness token of an endpoint.
    fn endpoint_token(&self, kind: &str, id: u32, fq_topic: &str, msg: RosMsg, qos: Qos) -> String {
        let n = &self.inner;
        let d = msg.desc();
        format!(
            "@ros2_lv/{}/{}/{}/{id}/{kind}/%/{}/{}/{}/{}/{}/{}",
            n.domain,
            n.zid,
            n.node_id,
            names::mangle(&n.namespace),
            n.name,
            names::mangle(fq_topic),
            d.dds_name(),
            d.rihs01(),
            qos.token()
        )
    }

    fn endpoint(
        &self,
        kind: &str,
        topic: &str,
        msg: RosMsg,
        qos: Qos,
    ) -> Result<Endpoint, Ros2Error> {
        let fq = self.resolve(topic)?;
        let id = self.inner.next_entity.fetch_add(1, Ordering::Relaxed);
        let token_key = self.endpoint_token(kind, id, &fq, msg, qos);
        // rmw_zenoh's GID: XXH3-128 of the token, low 64 bits first.
        let gid = xxhash_rust::xxh3::xxh3_128(token_key.as_bytes()).to_le_bytes();
        let token = self
            .inner
            .session
            .liveliness()
            .declare_token(token_key)
            .wait()
            .map_err(|e| Ros2Error::Declare {
                topic: fq.clone(),
                what: "liveliness token",
                message: e.to_string(),
            })?;
        Ok(Endpoint {
            key: self.data_key(&fq, msg),
            topic: fq,
            gid,
            _token: token,
        })
    }
}

/// The messages a subscriber accepts.
enum Accept {
    /// `sensor_msgs/msg/JointState`, mapped onto a chain.
    JointState(JointStateDecoder),
    /// Any of the sensor types (tactile, ToF, bytes, command), decoded into
    /// the matching priostack type: the input port then checks the type.
    Sensor,
}

/// Refusals of one subscriber: kept for [`Subscriber::last_refusal`] and
/// logged.
struct Refusals {
    topic: String,
    count: AtomicU64,
    kinds_seen: AtomicU32,
    last: Mutex<Option<String>>,
}

impl Refusals {
    fn note(&self, why: &Refusal) {
        let n = self.count.fetch_add(1, Ordering::Relaxed) + 1;
        let bit = 1u32 << why.kind();
        let first_of_kind = self.kinds_seen.fetch_or(bit, Ordering::Relaxed) & bit == 0;
        let text = format!("ROS 2 topic `{}`: {why}", self.topic);
        // The first refusal of each kind, then every power of ten: a flood
        // of bad messages cannot flood stderr.
        let power_of_ten = n.checked_ilog10().is_some_and(|e| 10u64.pow(e) == n);
        if first_of_kind || power_of_ten {
            eprintln!("priostack-ros2: refused message (#{n} refused) on {text}");
        }
        if let Ok(mut last) = self.last.lock() {
            *last = Some(text);
        }
    }
}

/// Why one sample was refused.
#[derive(Debug, thiserror::Error)]
enum Refusal {
    #[error("type `{0}` is not one priostack reads here")]
    Type(String),
    #[error("type `{dds}` with hash {found}, expected {expected}")]
    Hash {
        dds: String,
        found: String,
        expected: String,
    },
    #[error(transparent)]
    Attachment(#[from] AttachmentError),
    #[error(transparent)]
    Msg(#[from] MsgError),
}

impl Refusal {
    /// A small number per kind of refusal (for logging each kind once).
    fn kind(&self) -> u32 {
        match self {
            Refusal::Type(_) => 0,
            Refusal::Hash { .. } => 1,
            Refusal::Attachment(AttachmentError::Missing) => 2,
            Refusal::Attachment(AttachmentError::Malformed(_)) => 3,
            Refusal::Msg(m) => match m {
                MsgError::Cdr(_) => 4,
                MsgError::MissingJoint(_) => 5,
                MsgError::DuplicateJoint(_) => 6,
                MsgError::TooManyNames(_) => 7,
                MsgError::Length { .. } => 8,
                MsgError::NotFinite { .. } => 9,
                MsgError::Cloud(_) => 10,
                MsgError::TooLarge { .. } => 11,
                MsgError::Clock { .. } => 12,
            },
        }
    }
}

/// Subscribing end of a ROS 2 topic.
pub struct Ros2Subscriber {
    topic: String,
    latest: LatestReader,
    refusals: Arc<Refusals>,
    _sub: zenoh::pubsub::Subscriber<()>,
    _endpoint: Endpoint,
}

impl Ros2Subscriber {
    /// `sensor_msgs/msg/JointState` on `topic`, mapped by name onto `chain`
    /// (the URDF chain's joint names, in chain order).
    pub fn joint_state(
        node: &Ros2Node,
        topic: &str,
        chain: &[String],
    ) -> Result<Ros2Subscriber, Ros2Error> {
        let decoder = JointStateDecoder::new(chain);
        let max_len = decoder.wire_len();
        Ros2Subscriber::open(
            node,
            topic,
            RosMsg::JointState,
            Accept::JointState(decoder),
            max_len,
        )
    }

    /// A sensor input (`kind` tactile, ToF, bytes, or a joint command) on
    /// `topic`, for priostack messages of up to `max_len` bytes.
    pub fn sensor(
        node: &Ros2Node,
        topic: &str,
        kind: MsgType,
        max_len: usize,
    ) -> Result<Ros2Subscriber, Ros2Error> {
        if kind == MsgType::JointState {
            return Err(Ros2Error::Unsupported {
                topic: topic.to_owned(),
                why: "a joint state needs the chain's joint names (Ros2Subscriber::joint_state)"
                    .into(),
            });
        }
        Ros2Subscriber::open(node, topic, RosMsg::for_wire(kind), Accept::Sensor, max_len)
    }

    fn open(
        node: &Ros2Node,
        topic: &str,
        msg: RosMsg,
        mut accept: Accept,
        max_len: usize,
    ) -> Result<Ros2Subscriber, Ros2Error> {
        let endpoint = node.endpoint("MS", topic, msg, Qos::SENSOR)?;
        let fq = endpoint.topic.clone();
        // Every type on this topic: the type and hash of each sample are
        // checked here, so a wrong one is refused and counted, not silently
        // never delivered (rmw_zenoh's exact key would do the latter).
        let key = format!("{}/{}/*/*", node.inner.domain, names::key_part(&fq));
        let (mut writer, latest) = priostack_zenoh::latest(max_len);
        let refusals = Arc::new(Refusals {
            topic: fq.clone(),
            count: AtomicU64::new(0),
            kinds_seen: AtomicU32::new(0),
            last: Mutex::new(None),
        });
        let log = refusals.clone();
        let stamps = node.inner.stamps;
        let expected: Vec<(RosMsg, String, String)> = [
            RosMsg::JointState,
            RosMsg::Float64MultiArray,
            RosMsg::UInt16MultiArray,
            RosMsg::UInt8MultiArray,
            RosMsg::PointCloud2,
        ]
        .into_iter()
        .map(|m| (m, m.desc().dds_name(), m.desc().rihs01()))
        .collect();
        let sub = node
            .inner
            .session
            .declare_subscriber(key)
            .callback_mut(move |sample: zenoh::sample::Sample| {
                let mut refusal = None;
                writer.write(|dst| {
                    let r = decode_sample(&sample, &expected, &mut accept, stamps, dst);
                    r.map_err(|e| refusal = Some(e)).ok()
                });
                if let Some(e) = refusal {
                    log.note(&e);
                }
            })
            .wait()
            .map_err(|e| Ros2Error::Declare {
                topic: fq.clone(),
                what: "subscriber",
                message: e.to_string(),
            })?;
        Ok(Ros2Subscriber {
            topic: fq,
            latest,
            refusals,
            _sub: sub,
            _endpoint: endpoint,
        })
    }
}

fn decode_sample(
    sample: &zenoh::sample::Sample,
    expected: &[(RosMsg, String, String)],
    accept: &mut Accept,
    stamps: Stamps,
    dst: &mut [u8],
) -> Result<usize, Refusal> {
    let key = sample.key_expr().as_str();
    let (rest, hash) = key.rsplit_once('/').unwrap_or(("", key));
    let dds = rest.rsplit_once('/').map_or(rest, |(_, t)| t);
    let Some((msg, _, want)) = expected.iter().find(|(_, name, _)| name == dds) else {
        return Err(Refusal::Type(dds.to_owned()));
    };
    if hash != want {
        return Err(Refusal::Hash {
            dds: dds.to_owned(),
            found: hash.to_owned(),
            expected: want.clone(),
        });
    }
    let att = sample.attachment().ok_or(AttachmentError::Missing)?;
    let att = Attachment::read(&att.to_bytes())?;
    let origin = Origin {
        publisher: run_id(&att.gid),
        sequence: u64::try_from(att.sequence).unwrap_or(0),
        source_ns: u64::try_from(att.source_timestamp).unwrap_or(0),
        stamps,
    };
    let payload = sample.payload().to_bytes();
    Ok(match accept {
        Accept::JointState(d) if *msg == RosMsg::JointState => d.decode(&payload, origin, dst)?,
        Accept::JointState(_) => return Err(Refusal::Type(dds.to_owned())),
        Accept::Sensor if *msg == RosMsg::JointState => return Err(Refusal::Type(dds.to_owned())),
        Accept::Sensor => msgs::decode_sensor(*msg, &payload, origin, dst)?,
    })
}

impl Subscriber for Ros2Subscriber {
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

    fn last_refusal(&self) -> Option<String> {
        self.refusals.last.lock().ok().and_then(|l| l.clone())
    }
}

/// One ROS 2 publication: key, GID, sequence, reusable buffers.
struct Outlet {
    endpoint: Endpoint,
    publisher: zenoh::pubsub::Publisher<'static>,
    format: AttachmentFormat,
    cdr: Vec<u8>,
    att: Vec<u8>,
    sequence: i64,
}

impl Outlet {
    fn open(
        node: &Ros2Node,
        topic: &str,
        msg: RosMsg,
        qos: Qos,
        max_cdr: usize,
    ) -> Result<Outlet, Ros2Error> {
        let endpoint = node.endpoint("MP", topic, msg, qos)?;
        let publisher = node
            .inner
            .session
            .declare_publisher(endpoint.key.clone())
            // A late command is worthless: drop rather than block the cycle.
            .congestion_control(CongestionControl::Drop)
            // Per-publisher reliability is unstable API in zenoh 1.10; the
            // link's default (reliable) carries both QoS kinds.
            .express(true)
            .priority(Priority::RealTime)
            .wait()
            .map_err(|e| Ros2Error::Declare {
                topic: endpoint.topic.clone(),
                what: "publisher",
                message: e.to_string(),
            })?;
        Ok(Outlet {
            endpoint,
            publisher,
            format: node.inner.format,
            cdr: Vec::with_capacity(max_cdr),
            att: Vec::with_capacity(80),
            sequence: 0,
        })
    }

    /// Put `self.cdr` with the next sequence (or `sequence` when the
    /// priostack message has its own) and `stamp_ns`.
    fn put(&mut self, sequence: Option<u64>, stamp_ns: u64) -> Result<(), String> {
        self.sequence = match sequence {
            Some(s) => i64::try_from(s).unwrap_or(i64::MAX),
            None => self.sequence + 1,
        };
        Attachment {
            sequence: self.sequence,
            source_timestamp: i64::try_from(stamp_ns).unwrap_or(i64::MAX),
            gid: self.endpoint.gid,
        }
        .write(self.format, &mut self.att);
        self.publisher
            .put(&self.cdr[..])
            .attachment(&self.att[..])
            .wait()
            .map_err(|e| e.to_string())
    }
}

/// Publishing end of a ROS 2 topic, for one priostack message type: a
/// joint command becomes a `Float64MultiArray` (and the stop flag a `Bool`
/// on the stop topic), sensor frames their types of [`msgs`]; the
/// attachment carries the priostack header's sequence and stamp.
pub struct Ros2Publisher {
    info: PortInfo,
    kind: MsgType,
    out: Outlet,
    names: Vec<String>,
    buf: AlignedBuf,
    stop: Option<(Outlet, Option<bool>, u64)>,
}

impl Ros2Publisher {
    /// Publish priostack messages of type `kind` (up to `max_len` bytes)
    /// on `topic`. A joint state needs [`Ros2Publisher::with_joint_names`].
    pub fn open(
        node: &Ros2Node,
        topic: &str,
        kind: MsgType,
        max_len: usize,
    ) -> Result<Ros2Publisher, Ros2Error> {
        let qos = match kind {
            MsgType::JointCommand => Qos::COMMAND,
            _ => Qos::SENSOR,
        };
        // CDR is never more than twice the wire message (u16 points become
        // 4-byte PointCloud2 points), plus layout and header fields.
        let out = Outlet::open(node, topic, RosMsg::for_wire(kind), qos, 2 * max_len + 256)?;
        Ok(Ros2Publisher {
            info: PortInfo::new(TRANSPORT, &out.endpoint.topic.clone(), max_len),
            kind,
            out,
            names: Vec::new(),
            buf: AlignedBuf::with_capacity(max_len),
            stop: None,
        })
    }

    /// A joint command publisher on `topic` that also publishes the stop
    /// flag (`std_msgs/msg/Bool`, true while the controller is stopping)
    /// on `stop_topic`: whenever it changes, and every
    /// [`STOP_FLAG_EVERY`] commands.
    pub fn command(
        node: &Ros2Node,
        topic: &str,
        stop_topic: &str,
        dof: usize,
    ) -> Result<Ros2Publisher, Ros2Error> {
        let mut p = Ros2Publisher::open(
            node,
            topic,
            MsgType::JointCommand,
            wire::joint_command_len(dof),
        )?;
        let stop = Outlet::open(node, stop_topic, RosMsg::Bool, Qos::COMMAND, 16)?;
        p.stop = Some((stop, None, 0));
        Ok(p)
    }

    /// The joint names a joint state is published with (chain order).
    pub fn with_joint_names(mut self, names: &[String]) -> Ros2Publisher {
        self.names = names.to_vec();
        self
    }

    /// The GID rmw_zenoh peers see for this publisher.
    pub fn gid(&self) -> [u8; attachment::GID_LEN] {
        self.out.endpoint.gid
    }

    /// Whether a subscriber is known to match.
    pub fn matched(&self) -> bool {
        self.out
            .publisher
            .matching_status()
            .wait()
            .map(|s| s.matching())
            .unwrap_or(false)
    }

    fn encode(&mut self, len: usize) -> Result<(u64, u64, Option<bool>), String> {
        let bytes = &self.buf.as_bytes()[..len];
        let (h, m) = wire::decode(bytes, self.kind).map_err(|e| e.to_string())?;
        let cdr = &mut self.out.cdr;
        let mut stopping = None;
        match m {
            Message::JointCommand { qdot, flags } => {
                msgs::encode_command(cdr, qdot);
                stopping = Some(flags & COMMAND_FLAG_STOPPING != 0);
            }
            Message::JointState { q, qdot } => {
                if self.names.len() != q.len() {
                    return Err(format!(
                        "a joint state of {} joints, {} joint names",
                        q.len(),
                        self.names.len()
                    ));
                }
                msgs::encode_joint_state(cdr, h.stamp_ns, &self.names, q, qdot);
            }
            Message::Tactile { raw } => msgs::encode_tactile(cdr, raw),
            Message::Tof {
                sensors,
                zones,
                distance_mm,
                status,
            } => msgs::encode_tof(cdr, h.stamp_ns, sensors, zones, distance_mm, status),
            Message::Bytes(data) => msgs::encode_bytes(cdr, data),
        }
        Ok((h.sequence, h.stamp_ns, stopping))
    }
}

impl Publisher for Ros2Publisher {
    fn send_with(&mut self, len: usize, fill: Fill<'_>) -> Result<(), SendError> {
        self.buf.fill_with(len, fill);
        let (sequence, stamp_ns, stopping) = self.encode(len).map_err(|e| self.info.error(e))?;
        self.out
            .put(Some(sequence), stamp_ns)
            .map_err(|e| self.info.error(e))?;
        if let (Some((stop, last, since)), Some(flag)) = (self.stop.as_mut(), stopping) {
            *since += 1;
            if *last != Some(flag) || *since >= STOP_FLAG_EVERY {
                *last = Some(flag);
                *since = 0;
                msgs::encode_bool(&mut stop.cdr, flag);
                stop.put(None, stamp_ns).map_err(|e| self.info.error(e))?;
            }
        }
        Ok(())
    }

    fn info(&self) -> &PortInfo {
        &self.info
    }
}

/// A `std_msgs/msg/String` publisher (monitoring JSON for `ros2 topic echo`).
pub struct Ros2TextPublisher {
    out: Outlet,
}

impl Ros2TextPublisher {
    /// On `topic`.
    pub fn open(node: &Ros2Node, topic: &str) -> Result<Ros2TextPublisher, Ros2Error> {
        Ok(Ros2TextPublisher {
            out: Outlet::open(node, topic, RosMsg::String, Qos::COMMAND, 64 * 1024)?,
        })
    }

    /// Publish `text`, stamped now.
    pub fn publish(&mut self, text: &str) -> Result<(), String> {
        msgs::encode_string(&mut self.out.cdr, text);
        self.out.put(None, wire::now_ns())
    }

    /// The fully qualified topic.
    pub fn topic(&self) -> &str {
        &self.out.endpoint.topic
    }
}
