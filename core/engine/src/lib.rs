//! priostack engine: everything between sensor samples and a joint-velocity command.
//!
//! - [`robot`]: serial-chain model from a URDF, forward kinematics, point Jacobians.
//! - [`compose`]: strict-priority null-space composition of task outputs, limits.
//! - [`perception`]: tactile skin → contacts, ToF zones → obstacles.
//! - [`config`]: the TOML stack file, with file:line:column errors.
//! - [`host`]: loads task plugins through the versioned C ABI.
//! - [`cycle`]: one control cycle wiring all of the above in caller-owned buffers.
//! - [`wire`]: the byte layout of every topic (joint state, command, tactile, ToF).
//! - [`monitor`]: snapshots of the running controller, handed off without blocking.
//! - [`io`]: the transport traits (`Subscriber`, `Publisher`) and input ports.

pub mod compose;
pub mod config;
pub mod cycle;
pub mod host;
pub mod io;
pub mod monitor;
pub mod perception;
pub mod robot;
pub mod wire;
