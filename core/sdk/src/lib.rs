//! The safe Rust side of the priostack plugin ABI, for plugin authors.
//!
//! Implement [`Task`] for a type, then export it with [`export_task!`]:
//!
//! ```
//! use priostack_sdk::{Context, Form, Output, Setup, Shape, Task, TaskError};
//!
//! #[derive(serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Params { gain: f64 }
//!
//! /// Drives joint 0 towards zero: one row, reference form.
//! struct Hold { gain: f64 }
//!
//! impl Task for Hold {
//!     type Params = Params;
//!     fn new(params: Params, _setup: &Setup) -> Result<Self, TaskError> {
//!         Ok(Hold { gain: params.gain })
//!     }
//!     fn shape(&self) -> Shape { Shape { max_rows: 1, form: Form::Reference } }
//!     fn update(&mut self, ctx: &Context, out: &mut Output) -> Result<(), TaskError> {
//!         out.set_rows(1);
//!         out.jacobian_row(0).fill(0.0);
//!         out.jacobian_row(0)[0] = 1.0;
//!         out.reference()[0] = -self.gain * ctx.q()[0];
//!         out.activation()[0] = 1.0;
//!         Ok(())
//!     }
//! }
//! priostack_sdk::export_task!(Hold);
//! # fn main() {}
//! ```
//!
//! The macro generates the exported `priostack_plugin` table and `extern "C"`
//! shims around the trait methods. The shims catch panics (they never cross the
//! boundary; the instance is poisoned and every later call fails), copy error
//! messages into the host's buffer, and deserialise `Params` from the task's
//! table in the stack file with `file:line:column` errors.

pub use priostack_abi as abi;
/// Re-exported so plugins need no direct dependency to declare `Params`.
pub use serde;
/// Re-exported for plugins that read TOML files of their own (for example waypoints).
pub use toml;

use std::borrow::Cow;
use std::path::{Path, PathBuf};

mod context;
mod export;
pub mod linalg;
mod params;
pub mod testing;
pub mod validate;

pub use context::{Context, Output};
pub use export::StaticTable;
pub use params::{Location, ParamsError, line_col, parse_params};
pub mod activation;

/// How a task's output is composed: [`Form::Reference`] or [`Form::Gradient`]
/// (the ABI's own enum, so plugin, host and composer share one definition).
pub use priostack_abi::Form;

/// Output buffer sizes a task needs, fixed at creation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Largest number of rows the task will ever fill.
    pub max_rows: usize,
    /// Output form.
    pub form: Form,
}

impl Shape {
    /// Up to `max_rows` rows with a task-space reference.
    pub const fn reference(max_rows: usize) -> Shape {
        Shape {
            max_rows,
            form: Form::Reference,
        }
    }

    /// Up to `max_rows` rows with a joint-space gradient.
    pub const fn gradient(max_rows: usize) -> Shape {
        Shape {
            max_rows,
            form: Form::Gradient,
        }
    }
}

/// An error from a task. Constructing one from a `&'static str` does not
/// allocate, so `update` can fail without touching the heap.
#[derive(Debug, Clone)]
pub struct TaskError(Cow<'static, str>);

impl TaskError {
    /// An error with a static message (no allocation).
    pub const fn new(message: &'static str) -> Self {
        Self(Cow::Borrowed(message))
    }
    /// An error with a formatted message (allocates; use outside the cycle).
    pub fn msg(message: impl std::fmt::Display) -> Self {
        Self(Cow::Owned(message.to_string()))
    }
    /// The message.
    pub fn message(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for TaskError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for TaskError {}

impl From<ParamsError> for TaskError {
    fn from(e: ParamsError) -> Self {
        TaskError::msg(e)
    }
}

/// A task plugin. Only `new`, `shape` and `update` are mandatory.
pub trait Task: Sized + Send + 'static {
    /// Parameters, deserialised from the task's `params` table in the stack file.
    /// Use `#[serde(deny_unknown_fields)]` so typos are errors.
    type Params: serde::de::DeserializeOwned;

    /// Build the task. May allocate, read files and validate; not on the cycle.
    fn new(params: Self::Params, setup: &Setup) -> Result<Self, TaskError>;

    /// Output buffer sizes; called once, right after `new`.
    fn shape(&self) -> Shape;

    /// Fill the outputs for this cycle: set the row count, the first `rows`
    /// rows of the Jacobian, the reference (or the gradient) and activations.
    /// Must not allocate, block or take unbounded time.
    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError>;

    /// Forget internal state (for example restart from the first waypoint).
    fn reset(&mut self) -> Result<(), TaskError> {
        Ok(())
    }
}

/// What a task knows at creation: the robot, the stack file, its inputs.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Number of joints.
    pub dof: usize,
    /// Link names; index = link index in frames and Jacobian requests.
    pub link_names: Vec<String>,
    /// Joint names.
    pub joint_names: Vec<String>,
    /// End-effector link index.
    pub tip_link: usize,
    /// Lower joint limits.
    pub q_min: Vec<f64>,
    /// Upper joint limits.
    pub q_max: Vec<f64>,
    /// Joint velocity limits.
    pub qd_max: Vec<f64>,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Task name in the stack.
    pub task_name: String,
    /// Stack file path.
    pub stack_path: PathBuf,
    /// Declared inputs (`uses`), in order.
    pub inputs: Vec<String>,
}

impl Setup {
    /// Index of a link by name.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.link_names.iter().position(|l| l == name)
    }

    /// Resolve a path written in the stack file (relative to the stack file's
    /// directory).
    pub fn resolve(&self, path: &str) -> PathBuf {
        let p = Path::new(path);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.stack_path.parent().unwrap_or(Path::new(".")).join(p)
        }
    }
}
