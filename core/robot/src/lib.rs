//! Serial-chain robot model from a URDF: the joints between a base and a tip link, the links
//! rigidly attached to that chain, their collision capsules, forward kinematics and point
//! Jacobians.
//!
//! [`RobotModel`] is built once (parsing, validation, allocation). [`Kinematics`] is the
//! per-cycle workspace: [`Kinematics::update`] computes every link frame once per cycle and the
//! Jacobian/capsule queries then read those frames; none of them allocate.
//!
//! Collision geometry: primitives are read with the URDF; meshes only when
//! [`RobotModel::body`] asks for them (module `meshes`).
//!
//! Link indices (`RobotModel::link_names`) are used everywhere (frames, capsules, the ABI).
//! Index 0 is the base; the base→tip path comes first in order, then the links hanging off the
//! path through fixed joints only (breadth first), so a link's parent always has a smaller index.

mod meshes;
mod model;

#[cfg(test)]
mod tests;

use nalgebra::{Isometry3, Point3, Vector3};

#[cfg(test)]
use model::guard_xml;
pub use model::{JointKind, JointLimits, RobotError, RobotModel, URDF_MAX_BYTES};

pub use meshes::{MESH_MAX_BYTES, MeshRef, MeshSearch, mesh_vertices};
pub use priostack_geometry::{Body, Capsule, ConvexHull, HullError};

/// Per-cycle kinematics workspace of one [`RobotModel`]; all buffers are sized in [`Kinematics::new`].
#[derive(Clone, Debug)]
pub struct Kinematics {
    /// base ← link, by link index.
    frames: Vec<Isometry3<f64>>,
    /// Joint axis in the base frame, by joint (dof) index.
    axes: Vec<Vector3<f64>>,
    /// A point on the joint axis (the joint frame origin) in the base frame, by joint index.
    origins: Vec<Vector3<f64>>,
}

impl Kinematics {
    /// Workspace for `model`, frames at the identity until the first [`Kinematics::update`].
    pub fn new(model: &RobotModel) -> Kinematics {
        Kinematics {
            frames: vec![Isometry3::identity(); model.link_names().len()],
            axes: vec![Vector3::zeros(); model.dof()],
            origins: vec![Vector3::zeros(); model.dof()],
        }
    }

    /// Computes all link frames (and joint axes) for the joint positions `q`. Allocation-free.
    ///
    /// # Panics
    /// If `q.len() != model.dof()` or the workspace was made for another model.
    pub fn update(&mut self, model: &RobotModel, q: &[f64]) {
        assert_eq!(
            q.len(),
            model.dof(),
            "Kinematics::update: q has {} entries, the model has {} joints",
            q.len(),
            model.dof()
        );
        assert_eq!(
            self.frames.len(),
            model.link_names().len(),
            "Kinematics::update: workspace built for another model"
        );
        self.frames[0] = Isometry3::identity();
        for l in 1..self.frames.len() {
            let spec = &model.links[l];
            // Parents precede children, so the parent's frame is already this cycle's.
            let parent = self.frames[spec.parent];
            let joint_frame = parent * spec.origin;
            let frame = match spec.joint {
                None => joint_frame,
                Some(j) => {
                    // The joint motion leaves its own axis invariant, so the axis in the base
                    // frame is the joint frame's rotation applied to the URDF axis.
                    self.axes[j] = joint_frame.rotation * model.axes[j].into_inner();
                    self.origins[j] = joint_frame.translation.vector;
                    joint_frame * model.joint_motion(j, q[j])
                }
            };
            self.frames[l] = frame;
        }
    }

    /// base ← link frames, indexed by link index.
    pub fn frames(&self) -> &[Isometry3<f64>] {
        &self.frames
    }

    /// base ← `link` frame.
    ///
    /// # Panics
    /// If `link` is out of range.
    pub fn frame(&self, link: usize) -> &Isometry3<f64> {
        &self.frames[link]
    }

    /// Position Jacobian (3 × dof) of `point` (base frame) rigidly attached to `link`: writes
    /// element (r, c) to `out[r * row_stride + c * col_stride]`. Columns of joints that do not
    /// move `link` are written as zero. Allocation-free.
    ///
    /// # Panics
    /// If `link` is out of range or `out` is too short for the layout.
    pub fn point_jacobian(
        &self,
        model: &RobotModel,
        link: usize,
        point: &Vector3<f64>,
        out: &mut [f64],
        row_stride: usize,
        col_stride: usize,
    ) {
        let moving = model.links[link].moving;
        for c in 0..model.dof() {
            let col = if c < moving {
                match model.kinds[c] {
                    JointKind::Revolute | JointKind::Continuous => {
                        self.axes[c].cross(&(point - self.origins[c]))
                    }
                    JointKind::Prismatic => self.axes[c],
                }
            } else {
                Vector3::zeros()
            };
            for r in 0..3 {
                out[r * row_stride + c * col_stride] = col[r];
            }
        }
    }

    /// 6 × dof geometric Jacobian of the origin of `link` (rows 0..3 linear velocity, rows 3..6
    /// angular velocity, both in the base frame); same layout rules as
    /// [`Kinematics::point_jacobian`].
    ///
    /// # Panics
    /// If `link` is out of range or `out` is too short for the layout.
    pub fn link_jacobian6(
        &self,
        model: &RobotModel,
        link: usize,
        out: &mut [f64],
        row_stride: usize,
        col_stride: usize,
    ) {
        let origin = self.frames[link].translation.vector;
        self.point_jacobian(model, link, &origin, out, row_stride, col_stride);
        let moving = model.links[link].moving;
        for c in 0..model.dof() {
            let w = if c < moving && model.kinds[c] != JointKind::Prismatic {
                self.axes[c]
            } else {
                Vector3::zeros()
            };
            for r in 0..3 {
                out[(r + 3) * row_stride + c * col_stride] = w[r];
            }
        }
    }

    /// Base-frame capsule endpoints: `out[i] = (a, b, radius)` of `model.capsules()[i]`.
    /// Entries of `out` past `model.capsules().len()` are left untouched.
    ///
    /// # Panics
    /// If `out.len() < model.capsules().len()`.
    pub fn world_capsules(&self, model: &RobotModel, out: &mut [(Point3<f64>, Point3<f64>, f64)]) {
        let caps = model.capsules();
        assert!(
            out.len() >= caps.len(),
            "Kinematics::world_capsules: out has {} entries, the model has {} capsules",
            out.len(),
            caps.len()
        );
        for (slot, cap) in out.iter_mut().zip(caps) {
            let f = &self.frames[cap.link];
            *slot = (f * Point3::from(cap.a), f * Point3::from(cap.b), cap.radius);
        }
    }
}
