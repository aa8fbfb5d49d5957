//! What a view draws that does not change during a run: the chain, its
//! collision geometry, the ToF mounts, the scene's boxes, the URDF.

use crate::Assets;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use priostack_engine::cycle::Runtime;
use priostack_engine::robot::{Body, RobotModel};
use std::path::Path;

/// One ToF input's sensors.
#[derive(Clone, Debug)]
pub struct TofInput {
    /// The input's index in the stack.
    pub input: usize,
    /// Its name (topics `/priostack/tof/<name>`, frames `tof/<name>/<s>`).
    pub name: String,
    /// Per sensor: its link and link ← sensor.
    pub mounts: Vec<(usize, Isometry3<f64>)>,
}

/// A box of the scene, base frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewBox {
    /// Name (entity `box/<name>`).
    pub name: String,
    /// Centre, m.
    pub center: [f64; 3],
    /// Half side lengths along the box's axes, m.
    pub half_extents: [f64; 3],
    /// base ← box rotation.
    pub rotation: UnitQuaternion<f64>,
}

impl ViewBox {
    /// From roll, pitch, yaw applied as Rz(yaw)·Ry(pitch)·Rx(roll) (the scene
    /// files' convention, `configs/scenes/README.md`).
    pub fn from_rpy(name: &str, center: [f64; 3], half_extents: [f64; 3], rpy: [f64; 3]) -> Self {
        ViewBox {
            name: name.to_owned(),
            center,
            half_extents,
            rotation: UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        }
    }
}

/// The static part of a view.
#[derive(Clone, Debug)]
pub struct Statics {
    /// The chain (link names and parents, forward kinematics).
    pub model: RobotModel,
    /// Its collision geometry (what the ToF self filter uses).
    pub body: Body,
    /// Input names, stack order.
    pub inputs: Vec<String>,
    /// Task names, priority order (their channels are advertised from the
    /// start; a task swapped in later gets its channel when it first runs).
    pub tasks: Vec<String>,
    /// The ToF inputs.
    pub tof: Vec<TofInput>,
    /// Raw counts per newton of each input (skin inputs that declare it).
    pub counts_per_newton: Vec<Option<f64>>,
    /// The scene's boxes, where known.
    pub boxes: Vec<ViewBox>,
    /// The URDF's text (`/robot_description`) and the meshes it names.
    pub urdf: Option<(String, Assets)>,
}

impl Statics {
    /// A controller's: its runtime's chain, geometry, inputs and URDF.
    pub fn of_runtime(rt: &Runtime) -> Statics {
        let inputs: Vec<String> = rt.input_names().map(str::to_owned).collect();
        let tof = inputs
            .iter()
            .enumerate()
            .filter_map(|(i, name)| {
                let mounts = rt.tof_mounts(i);
                (!mounts.is_empty()).then(|| TofInput {
                    input: i,
                    name: name.clone(),
                    mounts,
                })
            })
            .collect();
        let robot = &rt.stack().robot;
        Statics {
            model: rt.model().clone(),
            body: rt.body().clone(),
            counts_per_newton: rt.input_counts_per_newton().collect(),
            tasks: rt.task_names().map(str::to_owned).collect(),
            inputs,
            tof,
            boxes: Vec::new(),
            urdf: Assets::of_urdf(&robot.urdf, &robot.package_path),
        }
    }

    /// A plant's (no runtime): the chain and geometry it simulates, and the
    /// URDF at `urdf`.
    pub fn of_plant(
        model: RobotModel,
        body: Body,
        urdf: &Path,
        package_path: &[std::path::PathBuf],
    ) -> Statics {
        Statics {
            model,
            body,
            inputs: Vec::new(),
            tasks: Vec::new(),
            tof: Vec::new(),
            counts_per_newton: Vec::new(),
            boxes: Vec::new(),
            urdf: Assets::of_urdf(urdf, package_path),
        }
    }

    /// With the scene's boxes.
    pub fn with_boxes(mut self, boxes: Vec<ViewBox>) -> Statics {
        self.boxes = boxes;
        self
    }

    /// The frame name of ToF sensor `s` of input `name`.
    pub fn tof_frame(name: &str, s: usize) -> String {
        format!("tof/{name}/{s}")
    }
}

/// A vector of three from an array.
pub(crate) fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}
