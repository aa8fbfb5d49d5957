//! Recording a controller's cycles to MCAP and replaying them bit-exactly.
//!
//! A recording holds everything a [`Runtime`](priostack_engine::cycle::Runtime)
//! was given (time, joint positions, every input sample) and what it answered
//! (the command), so [`replay`] can run the same stack, or a changed one, on the
//! same inputs and say whether every command is bit-for-bit the same.
//!
//! # File format (`priostack.record/1`)
//!
//! An MCAP file (profile `priostack`, zstd chunks). Every priostack channel has
//! `message_encoding = "json"` and a schema with `encoding = "jsonschema"`
//! (draft 2020-12), so Foxglove and the Python `mcap` reader open it as is.
//! Log and publish times are the runtime's time in ns (negative times clamp to 0).
//!
//! | topic | schema | messages |
//! |---|---|---|
//! | `/priostack/stack` | `priostack.stack` | one, first: [`stack_json`](priostack_engine::monitor::stack_json) plus `record` (format, absolute stack directory, inputs) |
//! | `/priostack/input/<name>` | `priostack.input_sample` | one per **new** sample (its sequence differs from the last one recorded), written before the cycle that first saw it |
//! | `/priostack/cycle` | `priostack.cycle` | one per cycle: `{cycle, time, q, command, status}` |
//! | `/priostack/change` | `priostack.change` | one per change applied from outside the cycle, written before the first cycle computed with it: `{cycle, kind: "swap", path, text}` (a stack swapped in by `priostack ctl`), `{cycle, kind: "enable", task, on}` (a task switched off or on), `{cycle, kind: "stop"}` (a requested stop: `ctl stop`, a signal) |
//! | `/priostack/monitor` | `priostack.monitor` | optional monitoring states ([`SCHEMA`](priostack_engine::monitor::SCHEMA)) |
//! | `/tf`, `/priostack/tof/<input>`, ... | Foxglove's (`protobuf`) | the 3D view's channels, written through a [`ForeignTap`] (`docs/FOXGLOVE.md`); the replay skips them |
//!
//! Input samples are `{cycle, input, sequence, stamp, kind, ...}` with, by `kind`:
//! `tactile` → `raw: [u16]`; `tof` → `distance_mm: [u16], status: [u8]`;
//! `bytes` → `bytes: [u8]` (an array of numbers, not base64: readable in
//! Foxglove, and zstd takes most of the size back).
//!
//! Every `f64` is written by `serde_json` in its shortest round-trip form and
//! read back with `float_roundtrip`, so values (including `-0.0` and
//! subnormals) come back with the same bits. JSON has no NaN or infinity: a
//! non-finite value is written as the string `"NaN"`, `"inf"` or `"-inf"`
//! (the sign and payload of a NaN are not kept).

mod format;
pub mod hook;
mod replay;
mod write;

pub use format::{OwnedData, OwnedSample};
pub use hook::{ForeignTap, MonitorTap, Recording, RecordingHook, RecordingReport};
pub use replay::{
    Cycles, Mismatch, RecordedCycle, Replay, ReplayCycle, ReplayError, ReplayReport, replay,
};
pub use write::{CycleRecord, ForeignChannel, RecordError, Recorder};

/// Format name, in the stack message's `record.format`.
pub const FORMAT: &str = "priostack.record/1";
/// Topic of the stack message.
pub const TOPIC_STACK: &str = "/priostack/stack";
/// Topic of the per-cycle messages.
pub const TOPIC_CYCLE: &str = "/priostack/cycle";
/// Topic of the changes from outside the cycle.
pub const TOPIC_CHANGE: &str = "/priostack/change";
/// Topic of the monitoring states.
pub const TOPIC_MONITOR: &str = "/priostack/monitor";
/// Prefix of the input topics (`/priostack/input/<name>`).
pub const TOPIC_INPUT_PREFIX: &str = "/priostack/input/";
