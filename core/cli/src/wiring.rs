//! Opening topics on the transport a stack names: one iceoryx2 node, one
//! zenoh session and one ROS 2 node per process, created on first use and
//! shared by every input, output and the monitoring server. A stack that
//! uses the `ros2` transport and configures no zenoh session of its own
//! (no `[zenoh] config`, no `--zenoh-config`/`--listen`/`--connect`) puts
//! its zenoh topics and monitoring on the ROS 2 node's session, i.e.
//! through the ROS 2 router: one process, one connection.

use anyhow::{Context, Result, bail};
use priostack_engine::config::{InputKind, InputSection, Stack, Transport};
use priostack_engine::io::{Publisher, Subscriber};
use priostack_engine::wire::{self, MsgType};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber};
use priostack_ros2::attachment::AttachmentFormat;
use priostack_ros2::msgs::Stamps;
use priostack_ros2::{Ros2Config, Ros2Node, Ros2Publisher, Ros2Subscriber, Ros2TextPublisher};
use priostack_zenoh::{ZPublisher, ZSubscriber, ZenohConfig};
use std::path::{Path, PathBuf};

/// Messages a subscriber keeps queued before the newest replaces the oldest.
const SUBSCRIBER_DEPTH: usize = 4;

/// zenoh session options shared by the subcommands that open one.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ZenohArgs {
    /// zenoh JSON5 configuration file (default: the stack's `[zenoh] config`,
    /// else a peer listening on tcp/127.0.0.1:7447).
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Endpoint to listen on (repeatable), replacing the configuration's.
    #[arg(long = "listen")]
    pub listen: Vec<String>,
    /// Endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long = "connect")]
    pub connect: Vec<String>,
    /// The ROS 2 router to connect to, replacing `[ros2] router`.
    #[arg(long)]
    pub ros2_router: Option<String>,
}

impl ZenohArgs {
    /// The session configuration: flags over the file over built-in defaults.
    pub fn config(&self, stack_config: Option<&Path>) -> ZenohConfig {
        ZenohConfig {
            config_file: self
                .zenoh_config
                .clone()
                .or_else(|| stack_config.map(Path::to_path_buf)),
            mode: None,
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            multicast_scouting: false,
        }
    }
}

/// How a stack's ROS 2 node is opened, and its stop flag topic.
struct Ros2Setup {
    config: Ros2Config,
    stop_topic: String,
    monitor_topic: String,
    /// Zenoh topics and monitoring go through the ROS 2 session.
    share_session: bool,
}

/// The transports of one process.
pub struct Endpoints {
    name: String,
    zenoh: ZenohConfig,
    node: Option<Iox2Node>,
    session: Option<zenoh::Session>,
    ros2_setup: Option<Ros2Setup>,
    ros2: Option<Ros2Node>,
}

/// `ROS_DOMAIN_ID` as rmw reads it (unset or empty: 0).
pub fn env_domain_id() -> Result<u32> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => v
            .trim()
            .parse::<u32>()
            .ok()
            .filter(|d| *d <= 232)
            .with_context(|| format!("ROS_DOMAIN_ID `{v}` is not a domain id (0..=232)")),
        _ => Ok(0),
    }
}

impl Endpoints {
    /// Nothing opened yet; `name` names the iceoryx2 node.
    pub fn new(name: &str, zenoh: &ZenohArgs, stack_config: Option<&Path>) -> Result<Endpoints> {
        Ok(Endpoints {
            name: name.to_owned(),
            zenoh: zenoh.config(stack_config),
            node: None,
            session: None,
            ros2_setup: None,
            ros2: None,
        })
    }

    /// [`Endpoints::new`] for `stack`, with its `[ros2]` settings.
    pub fn for_stack(name: &str, zenoh: &ZenohArgs, stack: &Stack) -> Result<Endpoints> {
        let mut e = Endpoints::new(name, zenoh, stack.zenoh.config.as_deref())?;
        if stack.uses_ros2() {
            let r = &stack.ros2;
            let config = Ros2Config {
                domain_id: match r.domain_id {
                    Some(d) => d,
                    None => env_domain_id()?,
                },
                mode: r.mode.clone(),
                connect: vec![
                    zenoh
                        .ros2_router
                        .clone()
                        .unwrap_or_else(|| r.router.clone()),
                ],
                node: r.node.clone(),
                namespace: r.namespace.clone(),
                attachment: if r.attachment == "jazzy_0_2_3" {
                    AttachmentFormat::Jazzy023
                } else {
                    AttachmentFormat::Current
                },
                stamps: if r.stamps == "source" {
                    Stamps::Source
                } else {
                    Stamps::Header
                },
                ..Ros2Config::default()
            };
            let own_zenoh = stack.zenoh.config.is_some()
                || zenoh.zenoh_config.is_some()
                || !zenoh.listen.is_empty()
                || !zenoh.connect.is_empty();
            e.ros2_setup = Some(Ros2Setup {
                config,
                stop_topic: r.stop_topic.clone(),
                monitor_topic: r.monitor_topic.clone(),
                share_session: !own_zenoh,
            });
        }
        Ok(e)
    }

    /// The ROS 2 node (joined on first use).
    fn ros2(&mut self) -> Result<&Ros2Node> {
        if self.ros2.is_none() {
            let setup = self
                .ros2_setup
                .as_ref()
                .context("the ros2 transport needs a stack (Endpoints::for_stack)")?;
            let c = &setup.config;
            let node = Ros2Node::open(c).with_context(|| {
                format!(
                    "joining ROS 2 domain {} as node `{}` ({} to {:?})",
                    c.domain_id, c.node, c.mode, c.connect
                )
            })?;
            self.ros2 = Some(node);
        }
        Ok(self.ros2.as_ref().expect("just opened"))
    }

    /// A subscriber for stack input `input`, for messages up to `max_len`;
    /// `joints` are the chain's joint names (a ROS 2 joint state is mapped
    /// onto them by name).
    pub fn input(
        &mut self,
        input: &InputSection,
        max_len: usize,
        joints: &[String],
    ) -> Result<Box<dyn Subscriber>> {
        if input.transport != Transport::Ros2 {
            return self.subscriber(input.transport, &input.topic, max_len);
        }
        let topic = &input.topic;
        let node = self.ros2()?;
        Ok(Box::new(
            match input.kind {
                InputKind::JointState => Ros2Subscriber::joint_state(node, topic, joints),
                InputKind::Tactile => {
                    Ros2Subscriber::sensor(node, topic, MsgType::Tactile, max_len)
                }
                InputKind::Tof => Ros2Subscriber::sensor(node, topic, MsgType::Tof, max_len),
                InputKind::Bytes => Ros2Subscriber::sensor(node, topic, MsgType::Bytes, max_len),
            }
            .with_context(|| format!("ROS 2 subscriber on `{topic}`"))?,
        ))
    }

    /// The ROS 2 publisher of the monitoring JSON, when the stack uses ROS 2.
    pub fn ros2_monitor(&mut self) -> Result<Option<Ros2TextPublisher>> {
        let Some(topic) = self.ros2_setup.as_ref().map(|s| s.monitor_topic.clone()) else {
            return Ok(None);
        };
        let node = self.ros2()?;
        Ok(Some(Ros2TextPublisher::open(node, &topic).with_context(
            || format!("ROS 2 monitoring publisher on `{topic}`"),
        )?))
    }

    fn node(&mut self) -> Result<&Iox2Node> {
        if self.node.is_none() {
            self.node = Some(
                Iox2Node::new(&self.name)
                    .with_context(|| format!("creating iceoryx2 node `{}`", self.name))?,
            );
        }
        Ok(self.node.as_ref().expect("just created"))
    }

    /// The zenoh session (opened on first use; the ROS 2 node's when the
    /// stack shares it).
    pub fn session(&mut self) -> Result<&zenoh::Session> {
        if self.session.is_none() {
            let shared = self.ros2_setup.as_ref().is_some_and(|s| s.share_session);
            self.session = Some(if shared {
                self.ros2()?.session().clone()
            } else {
                priostack_zenoh::open_session(&self.zenoh)?
            });
        }
        Ok(self.session.as_ref().expect("just opened"))
    }

    /// A subscriber for `topic` on `transport`, for messages up to `max_len`.
    pub fn subscriber(
        &mut self,
        transport: Transport,
        topic: &str,
        max_len: usize,
    ) -> Result<Box<dyn Subscriber>> {
        Ok(match transport {
            Transport::Iceoryx2 => Box::new(
                Iox2Subscriber::open(self.node()?, topic, max_len, SUBSCRIBER_DEPTH)
                    .with_context(|| format!("iceoryx2 subscriber on `{topic}`"))?,
            ),
            Transport::Zenoh => Box::new(
                ZSubscriber::open(self.session()?, topic, max_len)
                    .with_context(|| format!("zenoh subscriber on `{topic}`"))?,
            ),
            Transport::Ros2 => bail!(
                "topic `{topic}`: a ROS 2 input is opened from its stack section (Endpoints::input)"
            ),
            Transport::Sim => {
                bail!("topic `{topic}` has transport \"sim\", which only `priostack sim` serves")
            }
        })
    }

    /// A publisher for `topic` on `transport`, for messages up to `max_len`.
    pub fn publisher(
        &mut self,
        transport: Transport,
        topic: &str,
        max_len: usize,
    ) -> Result<Box<dyn Publisher>> {
        Ok(match transport {
            Transport::Iceoryx2 => Box::new(
                Iox2Publisher::open(self.node()?, topic, max_len)
                    .with_context(|| format!("iceoryx2 publisher on `{topic}`"))?,
            ),
            Transport::Zenoh => Box::new(
                ZPublisher::open(self.session()?, topic, max_len)
                    .with_context(|| format!("zenoh publisher on `{topic}`"))?,
            ),
            Transport::Ros2 => {
                // The one ROS 2 output is the joint command.
                let dof = max_len.saturating_sub(wire::joint_command_len(0)) / 8;
                let stop_topic = self
                    .ros2_setup
                    .as_ref()
                    .map(|s| s.stop_topic.clone())
                    .unwrap_or_default();
                let node = self.ros2()?;
                Box::new(
                    Ros2Publisher::command(node, topic, &stop_topic, dof)
                        .with_context(|| format!("ROS 2 publisher on `{topic}`"))?,
                )
            }
            Transport::Sim => {
                bail!("topic `{topic}` has transport \"sim\", which only `priostack sim` serves")
            }
        })
    }
}
