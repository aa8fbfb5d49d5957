//! The TOML stack file: schema, loader and validation.
//!
//! A stack file declares the robot, the sensor inputs, perception settings, the
//! ordered tasks (first = highest priority) with their own parameter tables, the
//! composer, limits, output and monitoring. [`Stack::load`] parses it, resolves
//! every relative path against the file's directory and checks everything the
//! engine owns; any error names `file:line:column`, the task / input / section
//! concerned, and what was expected.
//!
//! Not checked here (done by the runtime, which has the URDF and the plugins):
//! that `base` / `tip` exist in the URDF, that plugins load, and the content of
//! task `params` (each plugin validates its own, from the same stack text; the
//! loader only refuses NaN / infinity anywhere in them).
//!
//! Defaults for optional keys are the `DEFAULT_*` constants of this module.

mod error;
mod raw;
mod validate;

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;

pub use error::{ConfigError, Location};

/// Default `robot.rate_hz`.
pub const DEFAULT_RATE_HZ: f64 = 1000.0;
/// Default `inputs.*.max_age_ms`.
pub const DEFAULT_MAX_AGE_MS: f64 = 100.0;
/// Default tactile `perception.*.threshold` (raw units above baseline).
pub const DEFAULT_TACTILE_THRESHOLD: f64 = 150.0;
/// Default tactile `perception.*.min_taxels`.
pub const DEFAULT_MIN_TAXELS: u32 = 1;
/// Default ToF `perception.*.max_distance` (m): the paper's d̄.
pub const DEFAULT_TOF_MAX_DISTANCE: f64 = 0.3;
/// Default ToF `perception.*.eps` (m): DBSCAN neighbourhood radius.
pub const DEFAULT_TOF_EPS: f64 = 0.05;
/// Default ToF `perception.*.min_points`: DBSCAN core-point threshold.
pub const DEFAULT_TOF_MIN_POINTS: u32 = 3;
/// Default ToF `perception.*.self_filter_margin` (m) added to the link capsules.
pub const DEFAULT_SELF_FILTER_MARGIN: f64 = 0.02;
/// Default `composer.damping` (λ of the singular-value-oriented regularisation).
pub const DEFAULT_DAMPING: f64 = 0.01;
/// Default `composer.sigma_threshold`.
pub const DEFAULT_SIGMA_THRESHOLD: f64 = 0.05;
/// Default `limits.joint_limit_margin` (rad).
pub const DEFAULT_JOINT_LIMIT_MARGIN: f64 = 0.1;
/// Default `limits.joint_limit_gain`.
pub const DEFAULT_JOINT_LIMIT_GAIN: f64 = 1.0;
/// Default `limits.velocity_scale`.
pub const DEFAULT_VELOCITY_SCALE: f64 = 1.0;
/// Default `limits.max_overruns` (libfranka stops after 20 consecutive drops).
pub const DEFAULT_MAX_OVERRUNS: u32 = 20;
/// Default `monitor.key_prefix`.
pub const DEFAULT_KEY_PREFIX: &str = "priostack";
/// Default `monitor.rate_hz`.
pub const DEFAULT_MONITOR_RATE_HZ: f64 = 50.0;

/// A byte range of the stack text with the 1-based line and column of its start.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct TextSpan {
    /// Byte offsets into [`Stack::text`].
    pub bytes: Range<usize>,
    /// 1-based line of `bytes.start`.
    pub line: usize,
    /// 1-based column (characters) of `bytes.start`.
    pub column: usize,
}

/// How samples travel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    /// In-process, lockstep with the built-in simulator.
    Sim,
    /// Shared memory on one host.
    Iceoryx2,
    /// Network (and monitoring).
    Zenoh,
    /// A ROS 2 graph over rmw_zenoh (`[ros2]`, `docs/ROS2.md`): topics are
    /// ROS 2 names, messages ROS 2 types.
    Ros2,
}

impl Transport {
    /// The spelling used in stack files.
    pub fn as_str(self) -> &'static str {
        match self {
            Transport::Sim => "sim",
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Zenoh => "zenoh",
            Transport::Ros2 => "ros2",
        }
    }
}

/// What an input carries, which decides the perception applied to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputKind {
    /// Tactile skin: raw taxel values → contacts.
    Tactile,
    /// Time-of-flight zone grids → obstacles.
    Tof,
    /// Measured joint positions / velocities.
    JointState,
    /// Opaque bytes handed to the tasks that use the input.
    Bytes,
}

impl InputKind {
    /// The spelling used in stack files.
    pub fn as_str(self) -> &'static str {
        match self {
            InputKind::Tactile => "tactile",
            InputKind::Tof => "tof",
            InputKind::JointState => "joint_state",
            InputKind::Bytes => "bytes",
        }
    }
}

/// Reaction when an input is older than its `max_age_ms`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnStale {
    /// Safe stop.
    Stop,
    /// Drop the tasks that use this input; keep the others running.
    DropTask,
    /// Keep using the last sample.
    Hold,
}

/// Reaction when a task plugin fails (error status, panic, NaN, wrong size).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OnError {
    /// Safe stop.
    #[default]
    Stop,
    /// Remove the task from the stack and continue.
    DropTask,
}

impl OnError {
    /// The name used in stack files.
    pub fn as_str(self) -> &'static str {
        match self {
            OnError::Stop => "stop",
            OnError::DropTask => "drop_task",
        }
    }
}

/// Periods an isolated task may take to answer by default. A late answer
/// within them is an overrun, counted and judged by `max_overruns` as for
/// an in-process task; the deadline is for a plugin that will not answer.
/// One period would turn every scheduling hiccup of a child process on a
/// non-real-time kernel into a fault (measured: 1 ms misses within seconds
/// on an idle 2-core machine); ten stay below a robot's 20 ms command
/// watchdog.
pub const DEFAULT_DEADLINE_PERIODS: f64 = 10.0;

/// Address-space limit of an isolated plugin's process by default, MiB.
pub const DEFAULT_MEMORY_MB: f64 = 1024.0;
/// The smallest `memory_mb` accepted.
pub const MIN_MEMORY_MB: f64 = 64.0;
/// The most `restart`s a task may ask for.
pub const MAX_RESTARTS: u32 = 100;

/// Where a task's plugin runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Isolation {
    /// In the controller's process: fastest, but the plugin shares its
    /// address space (a crash or a stray write is the controller's).
    #[default]
    None,
    /// In a child `priostack-plugin-host` process under resource limits: a
    /// crash, exit, hang, missed deadline or leak is a fault of the task,
    /// and the controller keeps running.
    Process,
}

impl Isolation {
    /// The name used in stack files.
    pub fn as_str(self) -> &'static str {
        match self {
            Isolation::None => "none",
            Isolation::Process => "process",
        }
    }
}

/// How one task's plugin runs (`[plugins]` defaults, task keys override).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IsolationSection {
    /// In-process or in a child process.
    pub isolation: Isolation,
    /// An isolated task must answer within this many ms of its call, else
    /// its process is killed and it is a fault (default:
    /// [`DEFAULT_DEADLINE_PERIODS`] periods).
    pub deadline_ms: f64,
    /// Address-space limit of an isolated task's process, MiB.
    pub memory_mb: f64,
    /// Fresh processes started after an isolated task's faults (with
    /// `on_error = "drop_task"`; the task ramps back in).
    pub restart: u32,
}

/// Null-space projector of the composer (see `core/compose/src/lib.rs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Projector {
    /// `P ← P − (J_k P)^# (J_k P)`: lower tasks never disturb higher ones.
    #[default]
    Recursive,
    /// The paper's eq. 18, for comparison.
    Paper,
}

/// `[robot]`.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotSection {
    /// URDF file, resolved against the stack file's directory; exists.
    pub urdf: PathBuf,
    /// Base link name (checked against the URDF by the runtime).
    pub base: String,
    /// Where `base` is written.
    pub base_span: TextSpan,
    /// Tip (end-effector) link name.
    pub tip: String,
    /// Where `tip` is written.
    pub tip_span: TextSpan,
    /// Control rate, Hz, finite and > 0.
    pub rate_hz: f64,
    /// Joint acceleration limits (rad/s²), each finite and > 0; `None` = the
    /// runtime's default for the robot.
    pub qdd_max: Option<Vec<f64>>,
    /// Joint jerk limits (rad/s³), each finite and > 0.
    pub jerk_max: Option<Vec<f64>>,
    /// Directories searched first for the URDF's `package://` mesh URIs
    /// (resolved against the stack file's directory; each exists); see
    /// `priostack_robot::MeshSearch`.
    pub package_path: Vec<PathBuf>,
    /// The `[robot]` table.
    pub span: TextSpan,
}

/// One `[inputs.NAME]`.
#[derive(Clone, Debug, PartialEq)]
pub struct InputSection {
    /// The key in `[inputs]`.
    pub name: String,
    /// How samples arrive.
    pub transport: Transport,
    /// Topic / service name.
    pub topic: String,
    /// What the samples are.
    pub kind: InputKind,
    /// Calibration file (tactile: taxel layout; tof: sensor mounting), resolved,
    /// exists; `Some` exactly for tactile and tof inputs.
    pub calibration: Option<PathBuf>,
    /// Oldest acceptable sample age, ms, finite and > 0.
    pub max_age_ms: f64,
    /// What to do when the input is stale.
    pub on_stale: OnStale,
    /// The input's table.
    pub span: TextSpan,
}

/// Tactile perception settings.
#[derive(Clone, Debug, PartialEq)]
pub struct TactilePerception {
    /// Activation threshold on raw value minus baseline, > 0.
    pub threshold: f64,
    /// Smallest number of adjacent active taxels that form a contact, ≥ 1.
    pub min_taxels: u32,
}

/// ToF perception settings.
#[derive(Clone, Debug, PartialEq)]
pub struct TofPerception {
    /// Points farther than this from their sensor are dropped (m), > 0.
    pub max_distance: f64,
    /// DBSCAN radius (m), > 0.
    pub eps: f64,
    /// DBSCAN core-point threshold, ≥ 1.
    pub min_points: u32,
    /// Margin around the robot's own capsules for the self filter (m), ≥ 0.
    pub self_filter_margin: f64,
}

/// `[perception.NAME]`: one per tactile / tof input (defaults when absent).
#[derive(Clone, Debug, PartialEq)]
pub enum PerceptionSection {
    /// For a tactile input.
    Tactile(TactilePerception),
    /// For a tof input.
    Tof(TofPerception),
}

/// Where a task's plugin comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PluginRef {
    /// A library name searched on the plugin path (`contact` →
    /// `libcontact.so` / `contact.dll` / `libcontact.dylib`).
    Name(String),
    /// A library file, resolved against the stack file's directory; exists.
    Path(PathBuf),
}

/// One `[[task]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskSection {
    /// Unique task name.
    pub name: String,
    /// The plugin implementing it.
    pub plugin: PluginRef,
    /// Where `plugin` is written (for load errors).
    pub plugin_span: TextSpan,
    /// Declared inputs the task reads, in the order written; all declared.
    pub uses: Vec<String>,
    /// Reaction to a plugin failure.
    pub on_error: OnError,
    /// Where the plugin runs and its limits there.
    pub isolation: IsolationSection,
    /// The task's `params` table (empty when absent), opaque to the engine;
    /// contains no NaN or infinity.
    pub params: toml::Table,
    /// Position in `[[task]]` (0 = highest priority); the plugin reads its
    /// parameters as `task[index].params` of [`Stack::text`].
    pub index: usize,
    /// The task's table (its `[[task]]` header).
    pub span: TextSpan,
}

/// `[composer]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ComposerSection {
    /// λ of the regularised pseudo-inverse, > 0.
    pub damping: f64,
    /// Singular values below this are damped, > 0.
    pub sigma_threshold: f64,
    /// Null-space projector.
    pub projector: Projector,
}

impl Default for ComposerSection {
    fn default() -> Self {
        ComposerSection {
            damping: DEFAULT_DAMPING,
            sigma_threshold: DEFAULT_SIGMA_THRESHOLD,
            projector: Projector::Recursive,
        }
    }
}

/// `[limits]`.
#[derive(Clone, Debug, PartialEq)]
pub struct LimitsSection {
    /// Width of the joint-limit activation band (rad), > 0.
    pub joint_limit_margin: f64,
    /// Gain of the joint-limit task, > 0.
    pub joint_limit_gain: f64,
    /// Fraction of the robot's velocity limits used, in (0, 1].
    pub velocity_scale: f64,
    /// Consecutive cycle overruns before a safe stop, ≥ 1.
    pub max_overruns: u32,
    /// A cycle still running after this long is a stall (the stall
    /// watchdog brakes and ends the process), ms; `None`:
    /// [`DEFAULT_STALL_PERIODS`] periods, at least [`DEFAULT_STALL_MIN_MS`].
    pub stall_ms: Option<f64>,
}

/// Periods a cycle may run before it is a stall, unless `stall_ms` says.
pub const DEFAULT_STALL_PERIODS: f64 = 10.0;

/// The least default stall deadline, ms. A runnable thread under a
/// non-real-time scheduler on a busy machine waits its turn for tens of
/// milliseconds (12 ms seen on a loaded 2-core machine, not a stall); the
/// robot side's own command watchdog brakes sooner than this anyway.
pub const DEFAULT_STALL_MIN_MS: f64 = 100.0;

impl LimitsSection {
    /// The stall deadline at `rate_hz`.
    pub fn stall(&self, rate_hz: f64) -> std::time::Duration {
        std::time::Duration::from_secs_f64(
            self.stall_ms
                .unwrap_or((DEFAULT_STALL_PERIODS * 1e3 / rate_hz).max(DEFAULT_STALL_MIN_MS))
                * 1e-3,
        )
    }
}

impl Default for LimitsSection {
    fn default() -> Self {
        LimitsSection {
            joint_limit_margin: DEFAULT_JOINT_LIMIT_MARGIN,
            joint_limit_gain: DEFAULT_JOINT_LIMIT_GAIN,
            velocity_scale: DEFAULT_VELOCITY_SCALE,
            max_overruns: DEFAULT_MAX_OVERRUNS,
            stall_ms: None,
        }
    }
}

/// `[output]`: where joint commands go.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputSection {
    /// Transport of the command topic.
    pub transport: Transport,
    /// Command topic.
    pub topic: String,
}

/// `[monitor]`. Absent section = disabled; present = enabled unless
/// `enabled = false`.
#[derive(Clone, Debug, PartialEq)]
pub struct MonitorSection {
    /// Publish monitoring over zenoh.
    pub enabled: bool,
    /// Zenoh key prefix (a valid key expression without wildcards).
    pub key_prefix: String,
    /// Decimated publishing rate, Hz, > 0.
    pub rate_hz: f64,
    /// Accept stack reload / gain / stop requests (off by default).
    pub allow_remote_writes: bool,
}

impl Default for MonitorSection {
    fn default() -> Self {
        MonitorSection {
            enabled: false,
            key_prefix: DEFAULT_KEY_PREFIX.to_owned(),
            rate_hz: DEFAULT_MONITOR_RATE_HZ,
            allow_remote_writes: false,
        }
    }
}

/// `[zenoh]`: the zenoh session used by zenoh inputs, outputs and monitoring.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ZenohSection {
    /// A zenoh JSON5 configuration file, resolved, exists; `None` = the
    /// built-in default (peer listening on `tcp/127.0.0.1:7447`, no multicast
    /// scouting, as `configs/zenoh/peer.json5`).
    pub config: Option<PathBuf>,
}

/// rmw_zenoh's router endpoint (`ros2 run rmw_zenoh_cpp rmw_zenohd`).
pub const DEFAULT_ROS2_ROUTER: &str = "tcp/127.0.0.1:7447";
/// Where the stop flag goes (`std_msgs/msg/Bool`).
pub const DEFAULT_ROS2_STOP_TOPIC: &str = "/priostack/stopping";
/// Where the monitoring JSON goes (`std_msgs/msg/String`).
pub const DEFAULT_ROS2_MONITOR_TOPIC: &str = "/priostack/monitor";

/// `[ros2]`: how the `ros2` transport joins a ROS 2 graph (`docs/ROS2.md`).
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Section {
    /// `ROS_DOMAIN_ID`; `None` = the environment's, else 0.
    pub domain_id: Option<u32>,
    /// The router endpoint to connect to.
    pub router: String,
    /// `"client"` (default) or `"peer"`.
    pub mode: String,
    /// Node name.
    pub node: String,
    /// Node namespace (`""` = root).
    pub namespace: String,
    /// Attachment layout: `"current"` (rmw_zenoh ≥ 0.2.4) or `"jazzy_0_2_3"`.
    pub attachment: String,
    /// Stop flag topic.
    pub stop_topic: String,
    /// Monitoring JSON topic (when `[monitor]` is enabled).
    pub monitor_topic: String,
    /// Input stamps: `"header"` (`header.stamp`, checked against the
    /// publisher's clock) or `"source"` (the publication time).
    pub stamps: String,
}

impl Default for Ros2Section {
    fn default() -> Self {
        Ros2Section {
            domain_id: None,
            router: DEFAULT_ROS2_ROUTER.to_owned(),
            mode: "client".to_owned(),
            node: "priostack".to_owned(),
            namespace: String::new(),
            attachment: "current".to_owned(),
            stop_topic: DEFAULT_ROS2_STOP_TOPIC.to_owned(),
            monitor_topic: DEFAULT_ROS2_MONITOR_TOPIC.to_owned(),
            stamps: "header".to_owned(),
        }
    }
}

/// A loaded and validated stack file.
#[derive(Clone, Debug, PartialEq)]
pub struct Stack {
    /// The file as the user named it (used in messages).
    pub path: PathBuf,
    /// Its full text (plugins read their `params` from it).
    pub text: String,
    /// Absolute directory relative paths are resolved against.
    pub dir: PathBuf,
    /// Directories searched for plugins given by name, resolved, in order.
    pub plugin_path: Vec<PathBuf>,
    /// `[robot]`.
    pub robot: RobotSection,
    /// `[inputs.*]` by name.
    pub inputs: BTreeMap<String, InputSection>,
    /// Perception settings for every tactile and tof input, by input name.
    pub perception: BTreeMap<String, PerceptionSection>,
    /// Tasks in priority order (first = highest); never empty.
    pub tasks: Vec<TaskSection>,
    /// `[composer]`.
    pub composer: ComposerSection,
    /// `[limits]`.
    pub limits: LimitsSection,
    /// `[output]`.
    pub output: OutputSection,
    /// `[monitor]`.
    pub monitor: MonitorSection,
    /// `[zenoh]`.
    pub zenoh: ZenohSection,
    /// `[ros2]` (defaults when absent).
    pub ros2: Ros2Section,
}

impl Stack {
    /// Whether any input or the output uses the `ros2` transport.
    pub fn uses_ros2(&self) -> bool {
        self.output.transport == Transport::Ros2
            || self.inputs.values().any(|i| i.transport == Transport::Ros2)
    }
}

impl Stack {
    /// Read, parse and validate the stack file at `path`.
    pub fn load(path: &Path) -> Result<Stack, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_str(&text, path)
    }

    /// Parse and validate `text` as if it were the file `path` (used for
    /// messages and to resolve relative paths; it need not exist).
    pub fn from_str(text: &str, path: &Path) -> Result<Stack, ConfigError> {
        validate::load(text, path)
    }

    /// 1-based (line, column) of the `index`-th task's table.
    ///
    /// # Panics
    /// If `task_index >= self.tasks.len()`.
    pub fn task_line_col(&self, task_index: usize) -> (usize, usize) {
        let span = &self.tasks[task_index].span;
        (span.line, span.column)
    }

    /// The location of a span of this stack, for messages of later stages
    /// (e.g. "unknown link" pointing at `robot.tip`).
    pub fn location(&self, span: &TextSpan) -> Location {
        Location {
            file: self.path.clone(),
            line: span.line,
            column: span.column,
        }
    }

    /// The task called `name`.
    pub fn task(&self, name: &str) -> Option<&TaskSection> {
        self.tasks.iter().find(|t| t.name == name)
    }
}

pub use priostack_location::line_col;

#[cfg(test)]
mod tests;
