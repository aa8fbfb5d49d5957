//! priostack in Foxglove: the controller's state as Foxglove's well-known
//! schemas (`FrameTransforms`, `SceneUpdate`, `PointCloud`, JSON for the
//! Plot panel), published live over the SDK's WebSocket server and written
//! into recordings next to priostack's own channels. The channels are
//! listed in `docs/FOXGLOVE.md`.
//!
//! Nothing here runs on the control thread. The loop hands monitoring
//! snapshots over a lock-free pool (`priostack_engine::monitor::channel`);
//! a [`ViewThread`] turns each into messages with a [`View`] (forward
//! kinematics, encoding, the SDK's sinks). A plant without a controller
//! (`priostack sim-robot`) fills [`PlantFrame`]s from a [`pool`] instead.

mod assets;
mod geometry;
mod pool;
mod record;
mod server;
mod statics;
mod thread;
mod view;

pub use assets::Assets;
pub use pool::{PoolRx, PoolTx, pool};
pub use record::{RecordOut, RecordSink};
pub use server::{DEFAULT_ADDRESS, LiveServer, parse_address};
pub use statics::{Statics, TofInput, ViewBox};
pub use thread::ViewThread;
pub use view::{PlantFrame, View};

/// What can go wrong starting a view.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// `--foxglove HOST:PORT` could not be read.
    #[error("--foxglove {given:?}: {why} (expected HOST:PORT, HOST or :PORT)")]
    Address {
        /// What was given.
        given: String,
        /// Why it was refused.
        why: String,
    },
    /// The WebSocket server did not start (port taken, bad host).
    #[error("the Foxglove server on {address} did not start: {message}")]
    Server {
        /// `HOST:PORT`.
        address: String,
        /// The SDK's error.
        message: String,
    },
    /// A channel could not be created.
    #[error("Foxglove channel {topic}: {message}")]
    Channel {
        /// Its topic.
        topic: String,
        /// The SDK's error.
        message: String,
    },
    /// The view thread could not be started.
    #[error("cannot start the Foxglove view thread: {0}")]
    Thread(std::io::Error),
}
