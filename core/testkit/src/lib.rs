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
use priostack_abi::{
    PS_ERR_PANIC, PS_OK, PsContact, PsContext, PsFrame, PsInput, PsMatrixMut, PsObstacle, PsSlice,
    PsSliceMut, PsStatus, PsStr, PsTaskOutput,
};
use priostack_engine::host::{CreateArgs, LoadError, Plugin, TaskForm, TaskInstance};
use priostack_engine::robot::{Kinematics, RobotModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::ffi::c_void;
use std::path::{Path, PathBuf};

pub mod alloc;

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
    w.frames = frames_of(&kin);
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

fn frames_of(kin: &Kinematics) -> Vec<PsFrame> {
    kin.frames()
        .iter()
        .map(|f| {
            let r = f.rotation.to_rotation_matrix();
            let m = r.matrix();
            PsFrame {
                position: [f.translation.x, f.translation.y, f.translation.z],
                rotation: [
                    m[(0, 0)],
                    m[(0, 1)],
                    m[(0, 2)],
                    m[(1, 0)],
                    m[(1, 1)],
                    m[(1, 2)],
                    m[(2, 0)],
                    m[(2, 1)],
                    m[(2, 2)],
                ],
            }
        })
        .collect()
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

const GUARD: f64 = -7.25e300;
const GUARD_WORDS: usize = 8;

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

    /// Run every check; the first failure is returned.
    pub fn run(&self) -> Result<Report, ConformanceError> {
        let model = self.robot.model()?;
        // 1. Handshake, through the real loader.
        let plugin = Plugin::load(&self.library)?;
        if plugin.name().is_empty() {
            return Err(ConformanceError::Table("empty plugin name".into()));
        }
        let v: Vec<&str> = plugin.version().split(['-', '+']).collect();
        let nums: Vec<&str> = v[0].split('.').collect();
        if nums.len() != 3 || nums.iter().any(|n| n.parse::<u64>().is_err()) {
            return Err(ConformanceError::Table(format!(
                "version `{}` is not semver x.y.z",
                plugin.version()
            )));
        }

        let world = World::new(&model, &self.uses);
        let stack_text = self.stack_text();
        let doc: toml::Table = stack_text
            .parse()
            .map_err(|e| ConformanceError::Create(format!("params are not valid TOML: {e}")))?;
        let params = doc
            .get("task")
            .and_then(|t| t.as_array())
            .and_then(|a| a.first())
            .and_then(|t| t.get("params"))
            .cloned();
        let create = || -> Result<TaskInstance, ConformanceError> {
            let limits = model.limits();
            TaskInstance::create(
                plugin.clone(),
                &CreateArgs {
                    dof: model.dof(),
                    link_names: model.link_names(),
                    joint_names: model.joint_names(),
                    tip_link: model.tip(),
                    q_min: &limits.q_min,
                    q_max: &limits.q_max,
                    qd_max: &limits.qd_max,
                    rate_hz: 1000.0,
                    task_name: "conformance",
                    stack_path: &self.stack_path,
                    stack_text: &stack_text,
                    task_index: 0,
                    inputs: &self.uses,
                    params: params.as_ref(),
                },
            )
            .map_err(|e| ConformanceError::Create(e.to_string()))
        };

        // The counter must see the plugin's own allocations (its instance).
        let (first, create_allocs) = alloc::counted(create);
        let mut a = first?;
        let can_count = alloc::SUPPORTED && alloc::interposed() && create_allocs > 0;
        if alloc::SUPPORTED && self.require_alloc_check && !can_count {
            return Err(ConformanceError::Allocation(format!(
                "the counting allocator does not see the plugin's allocations \
                 (create made {create_allocs} counted allocations); is the test \
                 binary linked with priostack-testkit?"
            )));
        }
        let mut b = create()?;
        let (m, n) = (a.max_rows(), model.dof());
        if m == 0 || m > 100_000 {
            return Err(ConformanceError::Dimensions(format!(
                "max_rows = {m}; a task needs 1..=100000 rows"
            )));
        }
        let gradient = a.form() == TaskForm::Gradient;

        let states = self.random_states(&model);
        let mut bufs_a = Buffers::new(m, n);
        let mut bufs_b = Buffers::new(m, n);
        let mut max_rows_used = 0;
        let mut updates = 0;
        let half = states.len() / 2;
        let mut first_run: Vec<Vec<u64>> = Vec::with_capacity(half);

        // 2, 3, 5: two instances in lock step on the same random states.
        for (i, s) in states.iter().enumerate() {
            let mut ctx_store = world.context(&model, s, i as u64);
            for (inst, bufs, label) in [(&mut a, &mut bufs_a, "a"), (&mut b, &mut bufs_b, "b")] {
                let out = bufs.update(inst, &mut ctx_store, &model)?;
                updates += 1;
                check_valid(&out, m, n, gradient, bufs, i, label)?;
                max_rows_used = max_rows_used.max(out.rows);
            }
            if bufs_a.fingerprint() != bufs_b.fingerprint() {
                return Err(ConformanceError::Lifecycle(format!(
                    "two instances fed the same states differ at state {i}: \
                     the plugin keeps state outside its instance"
                )));
            }
            if i < half {
                first_run.push(bufs_a.fingerprint());
            }
        }
        // Reset: `a` must now repeat what a fresh instance did.
        a.reset()
            .map_err(|e| ConformanceError::Lifecycle(format!("reset failed: {}", e.message)))?;
        for (i, s) in states.iter().take(half).enumerate() {
            let mut ctx_store = world.context(&model, s, i as u64);
            let out = bufs_a.update(&mut a, &mut ctx_store, &model)?;
            updates += 1;
            check_valid(&out, m, n, gradient, &bufs_a, i, "a after reset")?;
            if self.reset_restores && bufs_a.fingerprint() != first_run[i] {
                return Err(ConformanceError::Lifecycle(format!(
                    "after reset, state {i} gives other outputs than a fresh instance did"
                )));
            }
        }

        // 6: allocation count over a second pass (everything warmed up).
        let mut alloc_counted_updates = 0;
        if can_count {
            let mut allocs = 0;
            for (i, s) in states.iter().enumerate() {
                let mut ctx_store = world.context(&model, s, (half + i) as u64);
                let (r, k) = alloc::counted(|| bufs_a.raw_update(&mut a, &mut ctx_store));
                allocs += k;
                if r != PS_OK {
                    return Err(ConformanceError::NotFinite(format!(
                        "state {i}: update returned status {r}: {}",
                        bufs_a.message()
                    )));
                }
                alloc_counted_updates += 1;
            }
            if allocs > 0 {
                return Err(ConformanceError::Allocation(format!(
                    "{allocs} heap allocations in {alloc_counted_updates} updates"
                )));
            }
        }

        // 4: hostile states, each on a fresh instance.
        let mut hostile = (0, 0);
        for h in Hostile::ALL {
            let mut inst = create()?;
            let mut bufs = Buffers::new(m, n);
            let mut ctx_store = world.context(&model, &states[0], 0);
            h.apply(&mut ctx_store, &model);
            let status = bufs.raw_update(&mut inst, &mut ctx_store);
            hostile.0 += 1;
            let rows = bufs.out.rows as usize;
            if !bufs.guards_intact() {
                return Err(ConformanceError::Containment(format!(
                    "{}: the plugin wrote past the host buffers",
                    h.name()
                )));
            }
            if status == PS_OK {
                if rows > m {
                    return Err(ConformanceError::Containment(format!(
                        "{}: rows = {rows} > max_rows = {m}",
                        h.name()
                    )));
                }
                continue;
            }
            hostile.1 += 1;
            if bufs.message().is_empty() {
                return Err(ConformanceError::Containment(format!(
                    "{}: status {status} without a message",
                    h.name()
                )));
            }
            if status == PS_ERR_PANIC {
                // Poisoned until reset, then usable again.
                let mut ok_store = world.context(&model, &states[1], 1);
                if bufs.raw_update(&mut inst, &mut ok_store) == PS_OK {
                    return Err(ConformanceError::Containment(format!(
                        "{}: the instance panicked but the next update succeeded (not poisoned)",
                        h.name()
                    )));
                }
                if inst.reset().is_err() {
                    return Err(ConformanceError::Containment(format!(
                        "{}: reset after a panic failed",
                        h.name()
                    )));
                }
                let mut ok_store = world.context(&model, &states[1], 2);
                let st = bufs.raw_update(&mut inst, &mut ok_store);
                if st != PS_OK {
                    return Err(ConformanceError::Containment(format!(
                        "{}: after a panic and reset, a valid state gives status {st}: {}",
                        h.name(),
                        bufs.message()
                    )));
                }
            }
        }
        drop((a, b));
        Ok(Report {
            name: plugin.name().to_owned(),
            version: plugin.version().to_owned(),
            max_rows: m,
            gradient_form: gradient,
            updates,
            max_rows_used,
            hostile,
            alloc_counted_updates,
        })
    }

    fn stack_text(&self) -> String {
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

    fn random_states(&self, model: &RobotModel) -> Vec<State> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let limits = model.limits();
        let n = model.dof();
        let links = model.link_names().len();
        (0..self.states)
            .map(|_| {
                let q: Vec<f64> = (0..n)
                    .map(|j| {
                        let lo = limits.q_min[j].max(-std::f64::consts::PI);
                        let hi = limits.q_max[j].min(std::f64::consts::PI);
                        rng.random_range(lo..=hi)
                    })
                    .collect();
                let qd: Vec<f64> = (0..n)
                    .map(|j| rng.random_range(-1.0..=1.0) * limits.qd_max[j])
                    .collect();
                let contacts = if self.contacts {
                    (0..rng.random_range(0..=4))
                        .map(|_| RandomContact {
                            link: rng.random_range(0..links) as u32,
                            offset: unit(&mut rng) * rng.random_range(0.0..0.1),
                            normal: unit(&mut rng),
                            force: rng.random_range(0.0..2000.0),
                            taxels: rng.random_range(1..20),
                        })
                        .collect()
                } else {
                    Vec::new()
                };
                let obstacles = if self.obstacles {
                    (0..rng.random_range(0..=3))
                        .map(|_| RandomObstacle {
                            link: rng.random_range(0..links) as u32,
                            distance: unit(&mut rng) * rng.random_range(0.02..0.5),
                            points: rng.random_range(1..64),
                        })
                        .collect()
                } else {
                    Vec::new()
                };
                State {
                    q,
                    qd,
                    contacts,
                    obstacles,
                }
            })
            .collect()
    }
}

fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let norm = v.norm();
        if norm > 0.1 && norm <= 1.0 {
            return v / norm;
        }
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

struct RandomContact {
    link: u32,
    offset: Vector3<f64>,
    normal: Vector3<f64>,
    force: f64,
    taxels: u32,
}

struct RandomObstacle {
    link: u32,
    distance: Vector3<f64>,
    points: u32,
}

struct State {
    q: Vec<f64>,
    qd: Vec<f64>,
    contacts: Vec<RandomContact>,
    obstacles: Vec<RandomObstacle>,
}

/// Everything a context borrows, owned by the testkit. Built before counting
/// starts; `context` only writes into its existing buffers.
struct World {
    input_names: Vec<String>,
    inputs: Vec<PsInput>,
}

struct CtxStore {
    q: Vec<f64>,
    qd: Vec<f64>,
    frames: Vec<PsFrame>,
    contacts: Vec<PsContact>,
    obstacles: Vec<PsObstacle>,
    inputs: Vec<PsInput>,
    cycle: u64,
    host: JacobianHost,
    refuse_jacobian: bool,
}

struct JacobianHost {
    model: *const RobotModel,
    kin: Kinematics,
    refuse: bool,
}

impl World {
    fn new(_model: &RobotModel, uses: &[String]) -> World {
        World {
            input_names: uses.to_vec(),
            inputs: Vec::new(),
        }
    }

    fn context(&self, model: &RobotModel, s: &State, cycle: u64) -> CtxStore {
        let mut kin = Kinematics::new(model);
        kin.update(model, &s.q);
        let frames = frames_of(&kin);
        let contacts = s
            .contacts
            .iter()
            .map(|c| {
                let o = frames[c.link as usize].position;
                PsContact {
                    link: c.link,
                    taxels: c.taxels,
                    point: [o[0] + c.offset.x, o[1] + c.offset.y, o[2] + c.offset.z],
                    normal: [c.normal.x, c.normal.y, c.normal.z],
                    force: c.force,
                }
            })
            .collect();
        let obstacles = s
            .obstacles
            .iter()
            .map(|o| {
                let p = frames[o.link as usize].position;
                let d = o.distance;
                PsObstacle {
                    sensor_link: o.link,
                    sensor: 0,
                    centroid: [p[0] + d.x, p[1] + d.y, p[2] + d.z],
                    sensor_position: p,
                    distance: [d.x, d.y, d.z],
                    points: o.points,
                    reserved: 0,
                }
            })
            .collect();
        let _ = &self.inputs;
        CtxStore {
            q: s.q.clone(),
            qd: s.qd.clone(),
            frames,
            contacts,
            obstacles,
            inputs: Vec::new(),
            cycle,
            host: JacobianHost {
                model,
                kin,
                refuse: false,
            },
            refuse_jacobian: false,
        }
        .with_inputs(&self.input_names)
    }
}

impl CtxStore {
    fn with_inputs(mut self, names: &[String]) -> Self {
        // The names live in `World`, which outlives every store.
        self.inputs = names
            .iter()
            .map(|name| PsInput {
                name: PsStr::new(name),
                kind: priostack_abi::PS_INPUT_BYTES,
                fresh: 1,
                sequence: self.cycle,
                stamp_ns: self.cycle * 1_000_000,
                bytes: priostack_abi::PsBytes {
                    ptr: std::ptr::null(),
                    len: 0,
                },
            })
            .collect();
        self
    }

    fn raw(&mut self) -> PsContext {
        self.host.refuse = self.refuse_jacobian;
        PsContext {
            struct_size: std::mem::size_of::<PsContext>(),
            time: self.cycle as f64 * 0.001,
            dt: 0.001,
            cycle: self.cycle,
            q: PsSlice {
                ptr: self.q.as_ptr(),
                len: self.q.len(),
            },
            qd: PsSlice {
                ptr: self.qd.as_ptr(),
                len: self.qd.len(),
            },
            frames: self.frames.as_ptr(),
            links: self.frames.len(),
            jacobian: Some(jacobian_service),
            host: (&self.host as *const JacobianHost).cast(),
            contacts: self.contacts.as_ptr(),
            n_contacts: self.contacts.len(),
            obstacles: self.obstacles.as_ptr(),
            n_obstacles: self.obstacles.len(),
            inputs: self.inputs.as_ptr(),
            n_inputs: self.inputs.len(),
        }
    }
}

/// The engine's Jacobian, served the way the runtime serves it (same checks).
unsafe extern "C" fn jacobian_service(
    host: *const c_void,
    link: u32,
    point: *const f64,
    out: PsMatrixMut,
) -> PsStatus {
    if host.is_null() || point.is_null() || out.ptr.is_null() {
        return priostack_abi::PS_ERR;
    }
    // SAFETY: `host` is the JacobianHost of the CtxStore that built this
    // context, alive for the update call; `point` has 3 values (ABI contract).
    let (h, p) = unsafe {
        (
            &*host.cast::<JacobianHost>(),
            [*point, *point.add(1), *point.add(2)],
        )
    };
    // SAFETY: the model outlives every store (owned by `Conformance::run`).
    let model = unsafe { &*h.model };
    let n = model.dof();
    if h.refuse
        || link as usize >= model.link_names().len()
        || out.rows < 3
        || out.cols != n
        || !p.iter().all(|v| v.is_finite())
    {
        return priostack_abi::PS_ERR;
    }
    let len = 2 * out.row_stride + n.saturating_sub(1) * out.col_stride + 1;
    // SAFETY: the plugin promises `out` covers 3 × n elements with its strides.
    let buf = unsafe { std::slice::from_raw_parts_mut(out.ptr, len) };
    h.kin.point_jacobian(
        model,
        link as usize,
        &Vector3::new(p[0], p[1], p[2]),
        buf,
        out.row_stride,
        out.col_stride,
    );
    PS_OK
}

/// Host output buffers of one instance, each followed by guard words.
struct Buffers {
    m: usize,
    n: usize,
    jac: Vec<f64>,
    reference: Vec<f64>,
    gradient: Vec<f64>,
    activation: Vec<f64>,
    out: PsTaskOutput,
    message: String,
}

struct Used {
    rows: usize,
}

impl Buffers {
    fn new(m: usize, n: usize) -> Buffers {
        let with_guard = |len: usize| vec![GUARD; len + GUARD_WORDS];
        let mut b = Buffers {
            m,
            n,
            jac: with_guard(m * n),
            reference: with_guard(m),
            gradient: with_guard(n),
            activation: with_guard(m),
            out: PsTaskOutput {
                rows: 0,
                reserved: 0,
                jacobian: PsMatrixMut {
                    ptr: std::ptr::null_mut(),
                    rows: m,
                    cols: n,
                    row_stride: n,
                    col_stride: 1,
                },
                reference: PsSliceMut {
                    ptr: std::ptr::null_mut(),
                    len: m,
                },
                gradient: PsSliceMut {
                    ptr: std::ptr::null_mut(),
                    len: n,
                },
                activation: PsSliceMut {
                    ptr: std::ptr::null_mut(),
                    len: m,
                },
                residual: 0.0,
                phase: 0,
                flags: 0,
            },
            message: String::with_capacity(1024),
        };
        b.out.jacobian.ptr = b.jac.as_mut_ptr();
        b.out.reference.ptr = b.reference.as_mut_ptr();
        b.out.gradient.ptr = b.gradient.as_mut_ptr();
        b.out.activation.ptr = b.activation.as_mut_ptr();
        b
    }

    /// One update without any allocation on the testkit's side.
    fn raw_update(&mut self, inst: &mut TaskInstance, store: &mut CtxStore) -> PsStatus {
        let ctx = store.raw();
        self.out.rows = 0;
        self.out.flags = 0;
        self.message.clear();
        match inst.update(&ctx, &mut self.out) {
            Ok(()) => PS_OK,
            Err(e) => {
                // Capacity 1024 ≥ the host's message buffer: no allocation.
                self.message.push_str(e.message);
                e.status
            }
        }
    }

    fn update(
        &mut self,
        inst: &mut TaskInstance,
        store: &mut CtxStore,
        _model: &RobotModel,
    ) -> Result<Used, ConformanceError> {
        let status = self.raw_update(inst, store);
        if status != PS_OK {
            return Err(ConformanceError::NotFinite(format!(
                "a valid random state (cycle {}) gave status {status}: {}",
                store.cycle,
                self.message()
            )));
        }
        Ok(Used {
            rows: self.out.rows as usize,
        })
    }

    fn message(&self) -> &str {
        &self.message
    }

    fn guards_intact(&self) -> bool {
        let (m, n) = (self.m, self.n);
        [
            &self.jac[m * n..],
            &self.reference[m..],
            &self.gradient[n..],
            &self.activation[m..],
        ]
        .iter()
        .all(|g| g.iter().all(|v| v.to_bits() == GUARD.to_bits()))
    }

    /// Bits of everything the host reads after an update.
    fn fingerprint(&self) -> Vec<u64> {
        let (r, n) = (self.out.rows as usize, self.n);
        let mut v = vec![r as u64, self.out.flags as u64, self.out.phase as u64];
        v.push(self.out.residual.to_bits());
        v.extend(self.jac[..r.min(self.m) * n].iter().map(|x| x.to_bits()));
        v.extend(self.reference[..r.min(self.m)].iter().map(|x| x.to_bits()));
        v.extend(self.activation[..r.min(self.m)].iter().map(|x| x.to_bits()));
        v.extend(self.gradient[..n].iter().map(|x| x.to_bits()));
        v
    }
}

fn check_valid(
    out: &Used,
    m: usize,
    n: usize,
    gradient: bool,
    b: &Buffers,
    state: usize,
    label: &str,
) -> Result<(), ConformanceError> {
    let r = out.rows;
    if r > m {
        return Err(ConformanceError::Dimensions(format!(
            "instance {label}, state {state}: rows = {r} > max_rows = {m}"
        )));
    }
    if !b.guards_intact() {
        return Err(ConformanceError::Dimensions(format!(
            "instance {label}, state {state}: the plugin wrote past the host buffers"
        )));
    }
    let bad = |what: &str, i: usize, v: f64| {
        Err(ConformanceError::NotFinite(format!(
            "instance {label}, state {state}: {what}[{i}] = {v}"
        )))
    };
    for (i, &v) in b.jac[..r * n].iter().enumerate() {
        if !v.is_finite() {
            return bad("jacobian", i, v);
        }
    }
    for (i, &v) in b.activation[..r].iter().enumerate() {
        if !(0.0..=1.0).contains(&v) {
            return Err(ConformanceError::Dimensions(format!(
                "instance {label}, state {state}: activation[{i}] = {v} is outside [0, 1]"
            )));
        }
    }
    if gradient {
        for (i, &v) in b.gradient[..n].iter().enumerate() {
            if !v.is_finite() {
                return bad("gradient", i, v);
            }
        }
    } else {
        for (i, &v) in b.reference[..r].iter().enumerate() {
            if !v.is_finite() {
                return bad("reference", i, v);
            }
        }
    }
    // The residual is for monitoring only; ±∞ is a legitimate "nothing
    // there" (the obstacle task's closest distance without obstacles).
    if b.out.residual.is_nan() {
        return bad("residual", 0, b.out.residual);
    }
    Ok(())
}

/// Hostile inputs the plugin must survive.
#[derive(Clone, Copy, Debug)]
enum Hostile {
    NanJoints,
    HugeJoints,
    BadContactLink,
    NanContact,
    BadObstacleLink,
    JacobianRefused,
}

impl Hostile {
    const ALL: [Hostile; 6] = [
        Hostile::NanJoints,
        Hostile::HugeJoints,
        Hostile::BadContactLink,
        Hostile::NanContact,
        Hostile::BadObstacleLink,
        Hostile::JacobianRefused,
    ];

    fn name(self) -> &'static str {
        match self {
            Hostile::NanJoints => "NaN joint positions",
            Hostile::HugeJoints => "joint positions of 1e6 rad",
            Hostile::BadContactLink => "a contact on link index 9999",
            Hostile::NanContact => "a contact with NaN point and force",
            Hostile::BadObstacleLink => "an obstacle on link index 9999",
            Hostile::JacobianRefused => "a Jacobian service that refuses every request",
        }
    }

    fn apply(self, s: &mut CtxStore, _model: &RobotModel) {
        let contact = PsContact {
            link: 1,
            taxels: 3,
            point: [0.3, 0.0, 0.5],
            normal: [0.0, 0.0, 1.0],
            force: 900.0,
        };
        let obstacle = PsObstacle {
            sensor_link: 1,
            sensor: 0,
            centroid: [0.3, 0.1, 0.5],
            sensor_position: [0.3, 0.0, 0.5],
            distance: [0.0, 0.1, 0.0],
            points: 10,
            reserved: 0,
        };
        match self {
            Hostile::NanJoints => s.q.fill(f64::NAN),
            Hostile::HugeJoints => s.q.fill(1e6),
            Hostile::BadContactLink => {
                s.contacts = vec![PsContact {
                    link: 9999,
                    ..contact
                }]
            }
            Hostile::NanContact => {
                s.contacts = vec![PsContact {
                    point: [f64::NAN; 3],
                    force: f64::NAN,
                    ..contact
                }]
            }
            Hostile::BadObstacleLink => {
                s.obstacles = vec![PsObstacle {
                    sensor_link: 9999,
                    ..obstacle
                }]
            }
            Hostile::JacobianRefused => {
                s.contacts = vec![contact];
                s.obstacles = vec![obstacle];
                s.refuse_jacobian = true;
            }
        }
    }
}
