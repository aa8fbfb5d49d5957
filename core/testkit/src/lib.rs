//! Conformance testkit for priostack task plugins.
//!
//! A plugin author calls [`Conformance`] (or the [`conformance!`] macro) from
//! their own tests. It loads the *built* library through the real loader
//! (`priostack_engine::host`, the code the runtime uses) and checks the ABI
//! contract of `docs/PLUGIN_GUIDE.md`:
//!
//! 1. **handshake**: the library loads (ABI major, table size, layout hash,
//!    mandatory functions), has a non-empty name and a `x.y.z` version;
//! 2. **lifecycle**: `create` → `update`… → `reset` → `update`… → `destroy`
//!    works, two instances fed the same states give bit-identical outputs
//!    (no hidden global state), and after `reset` an instance repeats what a
//!    fresh one does;
//! 3. **output dimensions**: `rows ≤ max_rows`, nothing is written past the
//!    host buffers (guard words after each one), activations in `[0, 1]`;
//! 4. **panic containment**: hostile states (NaN joints, out-of-range link
//!    indices, a Jacobian service that refuses) never crash the process; a
//!    failure returns a status with a UTF-8 message, a panic poisons the
//!    instance until `reset`;
//! 5. **finite outputs** on seeded random states within the joint limits, with
//!    random contacts and obstacles: status OK, every value the composer uses
//!    finite (the monitoring residual may be ±∞, not NaN);
//! 6. **no allocation in `update`**, counted at the libc level (see [`alloc`]).
//!
//! The robot is a real URDF chain ([`Robot::Panda`], [`Robot::Ur5`] or any
//! URDF), with frames and point Jacobians from the engine's kinematics.
//!
//! ```no_run
//! #[test]
//! fn conforms() {
//!     priostack_testkit::Conformance::new(priostack_testkit::library("my_task"))
//!         .params("gain = 1.0")
//!         .assert();
//! }
//! ```

use nalgebra::Vector3;
use priostack_abi::PsFrame;
use priostack_engine::host::LoadError;
use priostack_engine::host::call::copy_frames;
use priostack_engine::robot::{Kinematics, RobotModel};
use std::path::{Path, PathBuf};

pub mod alloc;
mod check;
mod states;

/// The Panda URDF shipped in `configs/robots/`.
pub const PANDA_URDF: &str = include_str!("../../../configs/robots/panda.urdf");
/// The UR5 URDF shipped in `configs/robots/`.
pub const UR5_URDF: &str = include_str!("../../../configs/robots/ur5.urdf");

/// The robot a plugin is checked on.
#[derive(Clone, Debug)]
pub enum Robot {
    /// Franka Panda, `panda_link0` → `panda_tcp` (7 joints).
    Panda,
    /// Universal Robots UR5, `base_link` → `tool0` (6 joints).
    Ur5,
    /// Any serial chain of a URDF.
    Urdf {
        /// URDF text.
        text: String,
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
    },
}

impl Robot {
    /// Build the model.
    pub fn model(&self) -> Result<RobotModel, ConformanceError> {
        let (text, base, tip) = match self {
            Robot::Panda => (PANDA_URDF, "panda_link0", "panda_tcp"),
            Robot::Ur5 => (UR5_URDF, "base_link", "tool0"),
            Robot::Urdf { text, base, tip } => (text.as_str(), base.as_str(), tip.as_str()),
        };
        RobotModel::from_urdf_str(text, base, tip)
            .map_err(|e| ConformanceError::Robot(e.to_string()))
    }
}

/// An SDK [`Setup`](priostack_sdk::Setup) for `robot`: its real link and joint
/// names, limits and tip, 1 kHz, task `test`, stack `test.toml`.
pub fn setup(robot: &Robot) -> Result<priostack_sdk::Setup, ConformanceError> {
    let model = robot.model()?;
    let l = model.limits();
    Ok(priostack_sdk::Setup {
        dof: model.dof(),
        link_names: model.link_names().to_vec(),
        joint_names: model.joint_names().to_vec(),
        tip_link: model.tip(),
        q_min: l.q_min.clone(),
        q_max: l.q_max.clone(),
        qd_max: l.qd_max.clone(),
        rate_hz: 1000.0,
        task_name: "test".into(),
        stack_path: PathBuf::from("test.toml"),
        inputs: Vec::new(),
    })
}

/// An SDK test [`World`](priostack_sdk::testing::World) of `robot` at `q`:
/// the real link frames and the engine's point Jacobians, for in-process
/// unit tests of a task with `priostack_sdk::testing::Harness` (finite
/// differences against the real kinematics, for example).
pub fn world(robot: &Robot, q: &[f64]) -> Result<priostack_sdk::testing::World, ConformanceError> {
    let model = robot.model()?;
    if q.len() != model.dof() {
        return Err(ConformanceError::Robot(format!(
            "q has {} values, the robot has {} joints",
            q.len(),
            model.dof()
        )));
    }
    let mut kin = Kinematics::new(&model);
    kin.update(&model, q);
    let mut w = priostack_sdk::testing::World::new(model.dof(), model.link_names().len());
    w.q = q.to_vec();
    w.frames = vec![PsFrame::default(); model.link_names().len()];
    copy_frames(&kin, &mut w.frames);
    let n = model.dof();
    w.jacobian = Box::new(move |link, p, out| {
        if link >= model.link_names().len() || out.len() < 3 * n {
            return false;
        }
        kin.point_jacobian(&model, link, &Vector3::from(p), out, n, 1);
        true
    });
    Ok(w)
}

/// Path of a plugin library called `name` (its `[lib] name`) built by Cargo
/// for the running test: looks next to the test executable (`target/<profile>/deps`)
/// and one level up (`target/<profile>`).
pub fn library(name: &str) -> PathBuf {
    let file = format!(
        "{}{name}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    let exe = std::env::current_exe().unwrap_or_default();
    let deps = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut candidates = vec![deps.join(&file)];
    if let Some(up) = deps.parent() {
        candidates.push(up.join(&file));
    }
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .unwrap_or_else(|| candidates[0].clone())
}

/// A conformance check failed (or could not run).
#[derive(Debug, thiserror::Error)]
pub enum ConformanceError {
    /// The robot URDF could not be used.
    #[error("robot model: {0}")]
    Robot(String),
    /// Handshake: the host refused the library.
    #[error("handshake: {0}")]
    Load(#[from] LoadError),
    /// Handshake: bad name or version in the table.
    #[error("handshake: {0}")]
    Table(String),
    /// `create` failed with the given params.
    #[error("lifecycle: create failed: {0}")]
    Create(String),
    /// Lifecycle order or instance independence violated.
    #[error("lifecycle: {0}")]
    Lifecycle(String),
    /// Output dimensions or buffer bounds violated.
    #[error("output dimensions: {0}")]
    Dimensions(String),
    /// A hostile state was not contained.
    #[error("panic containment: {0}")]
    Containment(String),
    /// A random valid state gave an error or a non-finite output.
    #[error("finite outputs: {0}")]
    NotFinite(String),
    /// `update` allocated.
    #[error("allocation: {0}")]
    Allocation(String),
}

/// What a passing check measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Plugin name from its table.
    pub name: String,
    /// Plugin version.
    pub version: String,
    /// `max_rows` of the shape.
    pub max_rows: usize,
    /// Output form.
    pub gradient_form: bool,
    /// Updates run on random valid states (all instances).
    pub updates: usize,
    /// Largest row count seen.
    pub max_rows_used: usize,
    /// Hostile states tried, and how many of them returned an error status.
    pub hostile: (usize, usize),
    /// Updates counted for allocations (0 when the platform cannot count).
    pub alloc_counted_updates: usize,
}

/// The conformance check of one plugin library with one parameter set.
#[derive(Clone, Debug)]
pub struct Conformance {
    library: PathBuf,
    params: String,
    robot: Robot,
    uses: Vec<String>,
    stack_path: PathBuf,
    states: usize,
    seed: u64,
    contacts: bool,
    obstacles: bool,
    reset_restores: bool,
    require_alloc_check: bool,
}

impl Conformance {
    /// Check the library at `library` (see [`library`]) with empty params,
    /// on the Panda, 200 random states, seed 1.
    pub fn new(library: impl Into<PathBuf>) -> Conformance {
        Conformance {
            library: library.into(),
            params: String::new(),
            robot: Robot::Panda,
            uses: Vec::new(),
            stack_path: std::env::current_dir()
                .unwrap_or_default()
                .join("conformance.toml"),
            states: 200,
            seed: 1,
            contacts: true,
            obstacles: true,
            reset_restores: true,
            require_alloc_check: true,
        }
    }
    /// The task's params table, as TOML (the body of `[task.params]`).
    pub fn params(mut self, toml: &str) -> Self {
        self.params = toml.to_owned();
        self
    }
    /// The robot.
    pub fn robot(mut self, robot: Robot) -> Self {
        self.robot = robot;
        self
    }
    /// Declared inputs (`uses`); each is served as an empty raw-bytes input.
    pub fn uses(mut self, inputs: &[&str]) -> Self {
        self.uses = inputs.iter().map(|s| (*s).to_owned()).collect();
        self
    }
    /// Path the task sees as its stack file (relative paths in params resolve
    /// against its folder; the file need not exist).
    pub fn stack_path(mut self, path: impl Into<PathBuf>) -> Self {
        self.stack_path = path.into();
        self
    }
    /// Number of random states.
    pub fn states(mut self, n: usize) -> Self {
        self.states = n.max(2);
        self
    }
    /// Seed of the random states.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Random states include contacts (default true).
    pub fn contacts(mut self, on: bool) -> Self {
        self.contacts = on;
        self
    }
    /// Random states include obstacles (default true).
    pub fn obstacles(mut self, on: bool) -> Self {
        self.obstacles = on;
        self
    }
    /// Whether to require that after `reset` the instance repeats a fresh
    /// instance's outputs (default true; turn off for tasks whose `reset` is
    /// documented to keep some state).
    pub fn reset_restores(mut self, on: bool) -> Self {
        self.reset_restores = on;
        self
    }
    /// On platforms where allocations cannot be counted, pass without that
    /// check instead of failing (default: fail on Linux/glibc if the counter
    /// is not live; skip elsewhere).
    pub fn require_alloc_check(mut self, on: bool) -> Self {
        self.require_alloc_check = on;
        self
    }

    /// Run the check and panic with the first failure (for `#[test]`s).
    pub fn assert(&self) -> Report {
        match self.run() {
            Ok(r) => r,
            Err(e) => panic!("{}: {e}", self.library.display()),
        }
    }

    pub(crate) fn stack_text(&self) -> String {
        let uses = self
            .uses
            .iter()
            .map(|u| format!("{u:?}"))
            .collect::<Vec<_>>()
            .join(", ");
        format!(
            "[[task]]\nname = \"conformance\"\nplugin = {:?}\nuses = [{uses}]\n[task.params]\n{}\n",
            self.library.display().to_string(),
            self.params
        )
    }
}

/// Generate a `#[test]` running [`Conformance`] on a library built by this crate.
///
/// `conformance!(test_name, "lib_name", "params toml")`, optionally followed
/// by builder calls: `conformance!(t, "x", "gain = 1.0", robot(Robot::Ur5))`.
#[macro_export]
macro_rules! conformance {
    ($test:ident, $lib:expr, $params:expr $(, $method:ident ( $($arg:expr),* ))* $(,)?) => {
        #[test]
        fn $test() {
            let report = $crate::Conformance::new($crate::library($lib))
                .params($params)
                $(.$method($($arg),*))*
                .assert();
            println!("{report:?}");
        }
    };
}
