//! Building a [`Runtime`] from a validated [`Stack`]: robot model, calibrations,
//! plugins, and every buffer the cycle will use, sized once here.

use super::tasks::{Instance, SlotSize};
use super::{
    CycleProbe, InputState, Lent, MAX_OPAQUE_BYTES, Perception, Runtime, Status, TaskSlot,
};
use crate::compose::{
    Composer, ComposerConfig, JointLimitsConfig, ProjectorMode, Saturator, franka_panda_jerk_max,
    franka_panda_limits,
};
use crate::config::{
    InputKind, Isolation, Location, PerceptionSection, PluginRef, Projector, Stack,
};
use crate::host::isolated::{SpawnError, SpawnSpec, Spawner};
use crate::host::{CreateError, LoadError, Plugin, TaskInstance, find_plugin, search_path};
use crate::perception::CalibrationFile;
use crate::perception::{
    CalibrationError, ContactExtractor, ObstacleExtractor, SkinCalibration, SkinParams,
    TofCalibration, TofParams,
};
use crate::robot::{Body, Kinematics, MeshSearch, RobotError, RobotModel};
use priostack_abi::PsFrame;
use std::collections::HashMap;
use std::sync::Arc;

/// Why a stack could not be turned into a runtime. Each names the place in
/// the stack file and the task or input concerned.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The URDF could not be loaded or has no such chain.
    #[error("{loc}: robot: {source}")]
    Robot {
        /// Where `[robot]` (or the offending link name) is written.
        loc: Location,
        /// Cause.
        source: Box<RobotError>,
    },
    /// Joint limits are unusable.
    #[error("{loc}: robot: {message}")]
    Limits {
        /// Where `[robot]` is written.
        loc: Location,
        /// What is wrong.
        message: String,
    },
    /// A calibration file is invalid for this robot.
    #[error("{loc}: input `{input}`: {source}")]
    Calibration {
        /// Where the input is declared.
        loc: Location,
        /// Input name.
        input: String,
        /// Cause.
        source: Box<CalibrationError>,
    },
    /// A plugin could not be found, loaded or checked.
    #[error("{loc}: task `{task}`: {source}")]
    Plugin {
        /// Where `plugin` is written.
        loc: Location,
        /// Task name.
        task: String,
        /// Cause.
        source: Box<LoadError>,
    },
    /// An isolated task's process could not be started, or its plugin
    /// refused to start in it.
    #[error("{loc}: task `{task}` (isolation = \"process\"): {source}")]
    Isolated {
        /// Where the task is declared.
        loc: Location,
        /// Task name.
        task: String,
        /// Cause.
        source: Box<SpawnError>,
    },
    /// A plugin refused its parameters or failed to start.
    #[error("{loc}: {source}")]
    Create {
        /// Where the task is declared.
        loc: Location,
        /// Cause (names task and plugin).
        source: Box<CreateError>,
    },
}

/// The joint acceleration limits of `stack`'s robot: `[robot] qdd_max`, else the
/// Franka table for a Panda; an error text for other robots without them.
pub fn acceleration_limits(stack: &Stack, model: &RobotModel) -> Result<Vec<f64>, String> {
    if let Some(q) = &stack.robot.qdd_max {
        if q.len() != model.dof() {
            return Err(format!(
                "qdd_max has {} entries but the chain has {} joints",
                q.len(),
                model.dof()
            ));
        }
        return Ok(q.clone());
    }
    let panda: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
    if model.joint_names() == panda.as_slice() {
        return Ok(franka_panda_limits().qdd_max);
    }
    Err(format!(
        "qdd_max (joint acceleration limits, rad/s²) is required for this robot ({} joints: {})",
        model.dof(),
        model.joint_names().join(", ")
    ))
}

/// `[robot] jerk_max`, else the Franka table for a Panda, else none (the safe stop is then
/// limited in acceleration only).
fn jerk_limits(stack: &Stack, model: &RobotModel) -> Option<Vec<f64>> {
    if let Some(j) = &stack.robot.jerk_max {
        return Some(j.clone());
    }
    let panda: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
    (model.joint_names() == panda.as_slice()).then(franka_panda_jerk_max)
}

/// Bytes of input `i`'s payload a task can be lent at most.
fn payload_capacity(input: &InputState) -> usize {
    match &input.perception {
        Perception::Skin { extractor, .. } => 2 * extractor.taxels(),
        Perception::Tof { extractor, .. } => 2 * extractor.total_zones(),
        Perception::None => MAX_OPAQUE_BYTES,
    }
}

pub(super) fn build(stack: Stack, spawner: Option<&dyn Spawner>) -> Result<Runtime, BuildError> {
    let robot_loc = stack.location(&stack.robot.span);
    let model = RobotModel::from_urdf_file(&stack.robot.urdf, &stack.robot.base, &stack.robot.tip)
        .map_err(|source| {
            let loc = match &source {
                RobotError::UnknownLink { role, .. } if *role == "base" => {
                    stack.location(&stack.robot.base_span)
                }
                RobotError::UnknownLink { .. } => stack.location(&stack.robot.tip_span),
                _ => robot_loc.clone(),
            };
            BuildError::Robot {
                loc,
                source: Box::new(source),
            }
        })?;
    let n = model.dof();
    let kin = Kinematics::new(&model);
    let dt = 1.0 / stack.robot.rate_hz;
    let body = if stack.inputs.values().any(|i| i.kind == InputKind::Tof) {
        model
            .body(&MeshSearch::new(stack.robot.package_path.clone()))
            .map_err(|source| BuildError::Robot {
                loc: robot_loc.clone(),
                source: Box::new(source),
            })?
    } else {
        Body::from_capsules(model.capsules().to_vec())
    };

    let limits = model.limits();
    let qdd_max = acceleration_limits(&stack, &model).map_err(|message| BuildError::Limits {
        loc: robot_loc.clone(),
        message,
    })?;
    let jl = JointLimitsConfig {
        q_min: limits.q_min.clone(),
        q_max: limits.q_max.clone(),
        qd_max: limits
            .qd_max
            .iter()
            .map(|v| v * stack.limits.velocity_scale)
            .collect(),
        qdd_max,
        margin: stack.limits.joint_limit_margin,
        gain: stack.limits.joint_limit_gain,
    };
    let mut saturator = Saturator::try_new(jl, dt).map_err(|e| BuildError::Limits {
        loc: robot_loc.clone(),
        message: e.to_string(),
    })?;
    saturator
        .set_jerk_limits(jerk_limits(&stack, &model))
        .map_err(|e| BuildError::Limits {
            loc: robot_loc.clone(),
            message: e.to_string(),
        })?;

    let link_index = |name: &str| model.link_index(name);
    let mut inputs = Vec::with_capacity(stack.inputs.len());
    let mut input_ids = HashMap::new();
    for (name, section) in &stack.inputs {
        let loc = stack.location(&section.span);
        let calib_err = |source| BuildError::Calibration {
            loc: loc.clone(),
            input: name.clone(),
            source: Box::new(source),
        };
        let perception = match (
            section.kind,
            section.calibration.as_ref(),
            stack.perception.get(name),
        ) {
            (InputKind::Tactile, Some(path), Some(PerceptionSection::Tactile(p))) => {
                let calib = SkinCalibration::load(path, &link_index).map_err(calib_err)?;
                let extractor = ContactExtractor::new(
                    &calib,
                    SkinParams {
                        threshold: p.threshold,
                        min_taxels: p.min_taxels as usize,
                    },
                );
                let contacts = extractor.new_output();
                Perception::Skin {
                    extractor,
                    contacts,
                }
            }
            (InputKind::Tof, Some(path), Some(PerceptionSection::Tof(p))) => {
                let calib = TofCalibration::load(path, &link_index).map_err(calib_err)?;
                let extractor = ObstacleExtractor::new(
                    &calib,
                    TofParams {
                        max_distance: p.max_distance,
                        eps: p.eps,
                        min_points: p.min_points as usize,
                        self_filter_margin: p.self_filter_margin,
                    },
                );
                let obstacles = extractor.new_output();
                Perception::Tof {
                    extractor,
                    obstacles,
                }
            }
            _ => Perception::None,
        };
        input_ids.insert(name.clone(), inputs.len());
        inputs.push(InputState {
            name: name.clone(),
            kind: section.kind,
            max_age: section.max_age_ms * 1e-3,
            on_stale: section.on_stale,
            last_sequence: None,
            last_refused: None,
            last_stamp: f64::NEG_INFINITY,
            stale: false,
            perception,
        });
    }

    let dirs = search_path(&stack.plugin_path);
    let stack_text: Arc<str> = Arc::from(stack.text.as_str());
    let most_uses = stack.tasks.iter().map(|t| t.uses.len()).max().unwrap_or(0);
    let mut loaded: HashMap<std::path::PathBuf, Arc<Plugin>> = HashMap::new();
    let mut tasks = Vec::with_capacity(stack.tasks.len());
    let mut max_rows = n; // the joint-limit level has one row per joint
    for task in &stack.tasks {
        let plugin_loc = stack.location(&task.plugin_span);
        let plugin_err = |source| BuildError::Plugin {
            loc: plugin_loc.clone(),
            task: task.name.clone(),
            source: Box::new(source),
        };
        let path = match &task.plugin {
            PluginRef::Path(p) => p.clone(),
            PluginRef::Name(name) => find_plugin(name, &dirs).map_err(plugin_err)?,
        };
        let uses: Vec<usize> = task.uses.iter().map(|u| input_ids[u]).collect();
        let (contact_cap, obstacle_cap) =
            uses.iter()
                .fold((0, 0), |(c, o), &u| match &inputs[u].perception {
                    Perception::Skin { contacts, .. } => (c + contacts.capacity(), o),
                    Perception::Tof { obstacles, .. } => (c, o + obstacles.capacity()),
                    Perception::None => (c, o),
                });
        let size = SlotSize {
            dof: n,
            contacts: contact_cap,
            obstacles: obstacle_cap,
            input_bytes: uses.iter().map(|&u| payload_capacity(&inputs[u])).collect(),
        };
        let instance = if task.isolation.isolation == Isolation::Process {
            // The library is never loaded here: its initialisers are the
            // stranger's code too.
            let isolated_err = |source| BuildError::Isolated {
                loc: stack.location(&task.span),
                task: task.name.clone(),
                source: Box::new(source),
            };
            let spawner = spawner.ok_or_else(|| {
                isolated_err(SpawnError::NoHost(
                    "this program cannot run a plugin in a process of its own (it was built \
                     without a plugin host; see core/plugin_host)"
                        .into(),
                ))
            })?;
            let spec = SpawnSpec {
                stack_path: stack.path.clone(),
                stack_text: stack_text.clone(),
                task_index: task.index,
                task_name: task.name.clone(),
                plugin: path,
                isolation: task.isolation,
                dof: n,
                links: model.link_names().len(),
                max_contacts: size.contacts,
                max_obstacles: size.obstacles,
                input_bytes: size.input_bytes.clone(),
            };
            Instance::Isolated(spawner.spawn(&spec).map_err(isolated_err)?)
        } else {
            let plugin = match loaded.get(&path) {
                Some(p) => p.clone(),
                None => {
                    let p = Plugin::load(&path).map_err(plugin_err)?;
                    loaded.insert(path.clone(), p.clone());
                    p
                }
            };
            Instance::Local(
                TaskInstance::create_for(plugin, &model, &stack, task).map_err(|source| {
                    BuildError::Create {
                        loc: stack.location(&task.span),
                        source: Box::new(source),
                    }
                })?,
            )
        };
        let m = instance.max_rows();
        max_rows = max_rows.max(m);
        tasks.push(TaskSlot::new(
            task.name.clone(),
            instance,
            uses,
            task.on_error,
            size,
        ));
    }

    let composer = Composer::new(
        n,
        max_rows,
        ComposerConfig {
            damping: stack.composer.damping,
            sigma_threshold: stack.composer.sigma_threshold,
            projector: match stack.composer.projector {
                Projector::Recursive => ProjectorMode::Recursive,
                Projector::Paper => ProjectorMode::Paper,
            },
        },
    );
    let links = model.link_names().len();
    Ok(Runtime {
        frames: vec![PsFrame::default(); links],
        lent: Lent::new(n, links),
        originals: Vec::with_capacity(most_uses),
        probe: Arc::new(CycleProbe::new(n)),
        inputs,
        tasks,
        composer,
        saturator,
        jl_jacobian: vec![0.0; n * n],
        jl_reference: vec![0.0; n],
        jl_activation: vec![0.0; n],
        jl_stats: Default::default(),
        command: vec![0.0; n],
        status: Status::Running,
        last_fault: None,
        stop_reason: None,
        faults: Default::default(),
        dt,
        start_time: None,
        time: 0.0,
        cycle: 0,
        last_cycle_ns: 0,
        stage_ns: Default::default(),
        kin,
        body,
        model,
        stack,
    })
}
