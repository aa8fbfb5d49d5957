//! priostack runtime: the layer that runs a stack file.
//!
//! - [`config`]: the TOML stack file, with file:line:column errors.
//! - [`host`]: loads task plugins through the versioned C ABI.
//! - [`cycle`]: one control cycle ([`cycle::Runtime`]) wiring robot model,
//!   perception, plugins, composer and limits in caller-owned buffers.
//! - [`control`]: the control loop ([`control::ControlLoop`]): a runtime wired to
//!   its input ports and command output, paced by a trigger, with hooks.
//! - [`monitor`]: snapshots of the running controller, handed off without blocking.
//!
//! The layers below are crates of their own (Cargo keeps every import one-way),
//! re-exported here so one dependency gives the whole engine:
//! [`robot`] (URDF, kinematics), [`compose`] (null-space composition, limits),
//! [`perception`] (skin → contacts, ToF → obstacles), [`wire`] (the byte layout
//! of every topic) and [`io`] (the transport port traits). docs/ARCHITECTURE.md
//! draws the layers.

pub use priostack_compose as compose;
pub use priostack_perception as perception;
pub use priostack_robot as robot;
pub use priostack_wire as wire;
pub use priostack_wire::port as io;

pub mod config;
pub mod control;
pub mod cycle;
pub mod host;
pub mod metrics;
pub mod monitor;
