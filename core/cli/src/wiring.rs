//! Opening topics on the transport a stack names: one iceoryx2 node and one
//! zenoh session per process, created on first use and shared by every
//! input, output and the monitoring server.

use anyhow::{Context, Result, bail};
use priostack_engine::config::Transport;
use priostack_engine::io::{Publisher, Subscriber};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber};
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

/// The transports of one process.
pub struct Endpoints {
    name: String,
    zenoh: ZenohConfig,
    node: Option<Iox2Node>,
    session: Option<zenoh::Session>,
}

impl Endpoints {
    /// Nothing opened yet; `name` names the iceoryx2 node.
    pub fn new(name: &str, zenoh: &ZenohArgs, stack_config: Option<&Path>) -> Result<Endpoints> {
        Ok(Endpoints {
            name: name.to_owned(),
            zenoh: zenoh.config(stack_config),
            node: None,
            session: None,
        })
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

    /// The zenoh session (opened on first use).
    pub fn session(&mut self) -> Result<&zenoh::Session> {
        if self.session.is_none() {
            self.session = Some(priostack_zenoh::open_session(&self.zenoh)?);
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
            Transport::Sim => {
                bail!("topic `{topic}` has transport \"sim\", which only `priostack sim` serves")
            }
        })
    }
}
