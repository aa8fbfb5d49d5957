//! The lockstep simulator: integrates the commanded joint velocity, finds
//! taxel and collision-geometry penetrations (the URDF's capsules, boxes and
//! mesh hulls) into the compliant boxes, and renders skin
//! and ToF frames at their own rates.
//!
//! Contact compliance (quasi-static; [`SimConfig::joint_damping`], infinite =
//! purely kinematic arm): the boxes push back. Every penetrating
//! collision piece and taxel feels `f = stiffness · depth` along the box's outward
//! normal; the arm is a joint admittance with damping `b`
//! ([`SimConfig::joint_damping`]), so the applied velocity is
//! `q̇ = q̇_cmd + Σ J_p(point)ᵀ f / b`, clamped to the velocity limits. Obstacles
//! therefore impede and deviate the arm, and collisions the skin cannot sense
//! (pieces without taxels) still have a physical effect.
//!
//! Every geometric query goes through parry3d (cuboids, capsules, convex
//! polyhedra, rays); the
//! only arithmetic done here is bounding-sphere culling and the sensor models.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use parry3d_f64::bounding_volume::{Aabb, BoundingVolume};
use parry3d_f64::query::epa::EPA;
use parry3d_f64::query::gjk::{self, CSOPoint, GJKResult, VoronoiSimplex};
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use parry3d_f64::shape::{Ball, Capsule, Cuboid};
use parry3d_f64::shape::{Shape, SupportMap};
use priostack_engine::perception::tof::zone_angle;
use priostack_engine::perception::{
    SkinCalibration, TOF_STATUS_NO_TARGET, TOF_STATUS_VALID, TofCalibration,
};
use priostack_engine::robot::{Body, Kinematics, MeshSearch, RobotModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::scene::Scene;

mod contact;
mod skin_model;
mod tof_model;

pub(crate) use contact::cast_capsule;
use contact::{Obstacle, box_iso};
use skin_model::Skin;
use tof_model::Tof;

/// VL53L5CX status the simulator writes for a randomly dropped zone
/// ("range valid but no wrap-around check", not usable): any status other
/// than 5 or 9 is invalid for the perception.
pub const TOF_STATUS_DROPPED: u8 = 4;

/// Raw counts above baseline per newton on one taxel of the simulated skin
/// (`SimConfig::skin_sensitivity`'s default; `configs/skins/panda.toml`
/// declares the same as its `counts_per_newton`).
pub const SKIN_COUNTS_PER_NEWTON: f64 = 250.0;

/// Simulation parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Seed of every random stream (sensor noise, dropouts).
    pub seed: u64,
    /// Integration step, seconds.
    pub dt: f64,
    /// Standard deviation of the ToF distance noise, metres.
    pub tof_noise_sigma: f64,
    /// Probability that a zone with a target reports an invalid status instead.
    pub tof_dropout: f64,
    /// Sub-rays per zone side: each zone casts `n × n` rays and reports the nearest.
    pub tof_subrays: usize,
    /// ToF frame rate, Hz.
    pub tof_rate_hz: f64,
    /// Standard deviation of the taxel noise, raw counts.
    pub tactile_noise_sigma: f64,
    /// Raw counts per newton of taxel force.
    pub skin_sensitivity: f64,
    /// Depth at which the skin's contact force has doubled over the linear law, metres:
    /// a taxel `δ` deep in a box of stiffness `k` feels `k·δ·(1 + δ/skin_stiffening)`
    /// (soft skin over a rigid link stiffens as it is compressed).
    pub skin_stiffening: f64,
    /// Share of a taxel's force that it passes on to its neighbours (spatial blur), in [0, 1).
    pub skin_spread: f64,
    /// Skin frame rate, Hz.
    pub skin_rate_hz: f64,
    /// Joint damping `b` of the contact admittance, N·m·s/rad (N·s/m for a prismatic
    /// joint): a contact torque `τ` adds `τ / b` to the commanded joint velocity.
    /// `f64::INFINITY` turns the compliance off (purely kinematic arm: obstacles never
    /// push back).
    pub joint_damping: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 0,
            dt: 0.001,
            tof_noise_sigma: 0.007,
            tof_dropout: 0.01,
            tof_subrays: 2,
            tof_rate_hz: 15.0,
            tactile_noise_sigma: 20.0,
            // With the default box stiffness (1000 N/m) a taxel 1 mm deep reads 300
            // counts, 2 mm 700, 10 mm 7500 and 20 mm 25000 (saturation): a light
            // 1–2 mm brush over a 2 cm face sums to a few thousand counts.
            skin_sensitivity: SKIN_COUNTS_PER_NEWTON,
            skin_stiffening: 0.005,
            skin_spread: 0.3,
            skin_rate_hz: 20.0,
            // b = 20 N·m·s/rad: with 1000 N/m boxes and lever arms of 0.3–0.6 m a 1 cm
            // capsule penetration pushes back at ≈ 0.2–0.4 rad/s, the order of the arm's
            // task velocities, so obstacles impede and deviate the arm as they do a real
            // one (`f64::INFINITY` = purely kinematic arm). Explicit integration: per
            // contact point the penetration shrinks by k·|J|²·dt/b ≈ 1000·0.5·0.001/20 =
            // 2.5 % a step, so up to ≈ 40 taxels in one contact relax without overshoot
            // (≈ 80 would oscillate); a 7.5 mm taxel pitch puts 10–20 taxels in a
            // column contact.
            joint_damping: 20.0,
        }
    }
}

/// Why a simulator could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The start index is not in the scene.
    #[error("{scene}: start index {index} out of range ({count} start poses)")]
    NoSuchStart {
        /// Scene file.
        scene: String,
        /// Requested index.
        index: usize,
        /// Number of start poses.
        count: usize,
    },
    /// The start pose has the wrong number of joints or violates a limit.
    #[error("{scene}: start \"{name}\": {message}")]
    BadStart {
        /// Scene file.
        scene: String,
        /// Start pose name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A configuration value is out of range.
    #[error("simulator config: {0}")]
    Config(String),
    /// A calibration refers to a link the robot model does not have.
    #[error("{what} refers to link index {link}, the robot model has {links} links")]
    BadLink {
        /// Which calibration entry.
        what: String,
        /// The link index.
        link: usize,
        /// Number of model links.
        links: usize,
    },
    /// The robot's collision geometry could not be read (a mesh missing,
    /// unreadable or flat).
    #[error("{0}")]
    Body(Box<priostack_engine::robot::RobotError>),
}

/// A borrowed sensor frame.
#[derive(Clone, Copy, Debug)]
pub struct SensorSample<'a, T: ?Sized> {
    /// Frame counter, from 0.
    pub sequence: u64,
    /// Simulated time the frame was taken, seconds.
    pub stamp: f64,
    /// The frame.
    pub data: &'a T,
}

/// A borrowed ToF frame: sensor-major, zone `i·zones + j` within a sensor.
#[derive(Clone, Copy, Debug)]
pub struct TofSample<'a> {
    /// Frame counter, from 0.
    pub sequence: u64,
    /// Simulated time the frame was taken, seconds.
    pub stamp: f64,
    /// Perpendicular distance per zone, millimetres (0 when there is no target).
    pub distance_mm: &'a [u16],
    /// VL53L5CX status per zone.
    pub status: &'a [u8],
}

/// What really happened (not visible to the controller). Capsule values are those
/// of the current step; taxel values those of the latest skin frame (taxel depths
/// are evaluated when a skin frame is rendered).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GroundTruth {
    /// Simulated time, seconds.
    pub time: f64,
    /// Sum of the taxel contact forces, N: what the skin feels, noise-free.
    pub contact_force: f64,
    /// Deepest taxel penetration into a box, metres.
    pub max_taxel_penetration: f64,
    /// Deepest penetration of a piece of the arm's collision geometry (capsule
    /// or mesh hull) into a box, metres.
    pub max_body_penetration: f64,
    /// Whether any taxel or collision piece is inside a box.
    pub in_contact: bool,
    /// Bit `l` set: link `l` has a taxel or collision piece inside a box.
    pub contact_links: u64,
    /// Bit `l` set: a collision piece of link `l` is inside a box but none of its taxels is (unsensed collision).
    pub unsensed_links: u64,
    /// Smallest distance from a ToF sensor origin to a box, metres (infinite without ToF or boxes).
    pub min_ring_distance: f64,
}

impl GroundTruth {
    /// Whether link `link` is in contact.
    pub fn link_in_contact(&self, link: usize) -> bool {
        link < 64 && self.contact_links & (1 << link) != 0
    }
}

/// The simulator (see the [crate docs](crate)).
pub struct Simulator {
    model: Arc<RobotModel>,
    kin: Kinematics,
    scene: Scene,
    config: SimConfig,
    steps: u64,
    time: f64,
    q: Vec<f64>,
    qdot: Vec<f64>,
    obstacles: Vec<Obstacle>,
    /// The arm's collision geometry (link frames): what boxes push, what ToF
    /// rays hit and what counts as a collision.
    body: Body,
    /// `body.capsules` in the base frame at the current `q`: a, b, radius.
    capsules: Vec<(Point3<f64>, Point3<f64>, f64)>,
    capsule_depth: Vec<f64>,
    /// Penetration of each of `body.hulls` into the boxes at the current `q`.
    hull_depth: Vec<f64>,
    skin: Option<Skin>,
    tof: Option<Tof>,
    skin_rng: ChaCha8Rng,
    tof_rng: ChaCha8Rng,
    /// GJK/EPA workspaces kept across steps: parry's `query::contact` builds a
    /// fresh EPA (heap buffers) per deep-penetration query.
    simplex: VoronoiSimplex,
    epa: EPA,
    /// Joint torque of the collision pieces' contacts at the current `q`, N·m.
    body_torque: Vec<f64>,
    /// Joint torque of all contacts applied during the last step, N·m.
    contact_torque: Vec<f64>,
    /// 3 × dof point Jacobian workspace, row-major.
    jac: Vec<f64>,
}

fn positive(name: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SimError::Config(format!(
            "{name} must be finite and > 0, got {v}"
        )))
    }
}

fn non_negative(name: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SimError::Config(format!(
            "{name} must be finite and >= 0, got {v}"
        )))
    }
}

impl Simulator {
    /// Builds a simulator with the arm at `scene.starts[start]`, at rest, and
    /// renders the first skin and ToF frames (time 0). The arm's collision
    /// geometry is the model's [`RobotModel::body`], meshes found from the
    /// URDF's directory and the environment (`priostack_robot::MeshSearch`).
    pub fn new(
        model: impl Into<Arc<RobotModel>>,
        scene: Scene,
        skin: Option<SkinCalibration>,
        tof: Option<TofCalibration>,
        start: usize,
        config: SimConfig,
    ) -> Result<Simulator, SimError> {
        let model = model.into();
        let body = model
            .body(&MeshSearch::default())
            .map_err(|e| SimError::Body(Box::new(e)))?;
        Simulator::with_body(model, body, scene, skin, tof, start, config)
    }

    /// [`Simulator::new`] with the arm's collision geometry given: a plant whose
    /// body differs from what the controller's URDF says, for example.
    pub fn with_body(
        model: impl Into<Arc<RobotModel>>,
        body: Body,
        scene: Scene,
        skin: Option<SkinCalibration>,
        tof: Option<TofCalibration>,
        start: usize,
        config: SimConfig,
    ) -> Result<Simulator, SimError> {
        let model = model.into();
        let links = model.link_names().len();
        if body.links_needed() > links {
            return Err(SimError::BadLink {
                what: "collision geometry".into(),
                link: body.links_needed() - 1,
                links,
            });
        }
        let scene_name = scene.path.display().to_string();
        positive("dt", config.dt)?;
        positive("skin_rate_hz", config.skin_rate_hz)?;
        positive("tof_rate_hz", config.tof_rate_hz)?;
        non_negative("tof_noise_sigma", config.tof_noise_sigma)?;
        non_negative("tactile_noise_sigma", config.tactile_noise_sigma)?;
        non_negative("skin_sensitivity", config.skin_sensitivity)?;
        if config.joint_damping.is_nan() || config.joint_damping <= 0.0 {
            return Err(SimError::Config(format!(
                "joint_damping must be > 0 (infinite: no contact compliance), got {}",
                config.joint_damping
            )));
        }
        positive("skin_stiffening", config.skin_stiffening)?;
        if !(0.0..1.0).contains(&config.skin_spread) {
            return Err(SimError::Config(format!(
                "skin_spread must be in [0, 1), got {}",
                config.skin_spread
            )));
        }
        if !(0.0..=1.0).contains(&config.tof_dropout) {
            return Err(SimError::Config(format!(
                "tof_dropout must be in [0, 1], got {}",
                config.tof_dropout
            )));
        }
        if !(1..=8).contains(&config.tof_subrays) {
            return Err(SimError::Config(format!(
                "tof_subrays must be in 1..=8, got {}",
                config.tof_subrays
            )));
        }

        let pose = scene
            .starts
            .get(start)
            .ok_or_else(|| SimError::NoSuchStart {
                scene: scene_name.clone(),
                index: start,
                count: scene.starts.len(),
            })?;
        let dof = model.dof();
        if pose.q.len() != dof {
            return Err(SimError::BadStart {
                scene: scene_name,
                name: pose.name.clone(),
                message: format!("q has {} joints, the robot has {dof}", pose.q.len()),
            });
        }
        let limits = model.limits();
        for (j, &qj) in pose.q.iter().enumerate() {
            if qj < limits.q_min[j] || qj > limits.q_max[j] {
                return Err(SimError::BadStart {
                    scene: scene_name,
                    name: pose.name.clone(),
                    message: format!(
                        "q[{j}] = {qj} is outside the limits [{}, {}] of {}",
                        limits.q_min[j],
                        limits.q_max[j],
                        model.joint_names()[j]
                    ),
                });
            }
        }
        let q = pose.q.clone();

        let obstacles = scene
            .boxes
            .iter()
            .map(|b| {
                let iso = box_iso(b.center, b.rpy);
                let shape = Cuboid::new(Vector3::from(b.half_extents));
                Obstacle {
                    aabb: shape.aabb(&iso),
                    radius: shape.half_extents.norm(),
                    iso,
                    shape,
                    stiffness: b.stiffness,
                }
            })
            .collect();

        let links = model.link_names().len();
        let skin = match skin {
            None => None,
            Some(cal) => Some(Self::build_skin(&cal, links)?),
        };
        let tof = match tof {
            None => None,
            Some(cal) => Some(Self::build_tof(&cal, links, config.tof_subrays)?),
        };

        let mut skin_rng = ChaCha8Rng::seed_from_u64(config.seed);
        skin_rng.set_stream(1);
        let mut tof_rng = ChaCha8Rng::seed_from_u64(config.seed);
        tof_rng.set_stream(2);

        let ncaps = body.capsules.len();
        let nhulls = body.hulls.len();
        let mut sim = Simulator {
            kin: Kinematics::new(&model),
            model,
            scene,
            config,
            steps: 0,
            time: 0.0,
            qdot: vec![0.0; dof],
            q,
            obstacles,
            body,
            capsules: vec![(Point3::origin(), Point3::origin(), 0.0); ncaps],
            capsule_depth: vec![0.0; ncaps],
            hull_depth: vec![0.0; nhulls],
            skin,
            tof,
            skin_rng,
            tof_rng,
            simplex: VoronoiSimplex::new(),
            epa: EPA::new(),
            body_torque: vec![0.0; dof],
            contact_torque: vec![0.0; dof],
            jac: vec![0.0; 3 * dof],
        };
        sim.warm_up_epa();
        sim.update_geometry();
        sim.render_due();
        Ok(sim)
    }

    /// Simulated time, seconds.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Joint positions, radians.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Joint velocities actually applied during the last step, rad/s.
    pub fn qdot(&self) -> &[f64] {
        &self.qdot
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The shared robot model.
    pub fn model_arc(&self) -> &Arc<RobotModel> {
        &self.model
    }

    /// Kinematics at the current `q`.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Joint torque of the box contacts applied during the last step, N·m (zeros
    /// with the compliance off, [`SimConfig::joint_damping`] infinite).
    pub fn contact_torque(&self) -> &[f64] {
        &self.contact_torque
    }

    /// Whether the boxes push back ([`SimConfig::joint_damping`] finite).
    pub fn compliant(&self) -> bool {
        self.config.joint_damping.is_finite()
    }

    /// Advances one `dt` with the commanded joint velocity: non-finite entries
    /// count as 0, each joint is limited to its velocity limit; with the contact
    /// compliance on, the contact torque at the current `q` over the joint damping
    /// is added and the sum limited again. `q` integrates explicitly and is clamped
    /// to the position limits (the applied velocity, [`Simulator::qdot`], reflects
    /// the clamping). Then contacts are updated and sensor frames rendered when
    /// their period has elapsed. Allocation-free.
    ///
    /// # Panics
    /// If `qdot_cmd.len() != self.model().dof()`.
    pub fn step(&mut self, qdot_cmd: &[f64]) {
        assert_eq!(
            qdot_cmd.len(),
            self.q.len(),
            "Simulator::step: command has {} joints, the robot has {}",
            qdot_cmd.len(),
            self.q.len()
        );
        let compliant = self.compliant();
        if compliant {
            self.update_contact_torque();
        }
        let dt = self.config.dt;
        let inv_b = 1.0 / self.config.joint_damping;
        let limits = self.model.limits();
        for (j, (&cmd, (q, qdot))) in qdot_cmd
            .iter()
            .zip(self.q.iter_mut().zip(self.qdot.iter_mut()))
            .enumerate()
        {
            let lim = limits.qd_max[j];
            let mut v = if cmd.is_finite() {
                cmd.clamp(-lim, lim)
            } else {
                0.0
            };
            if compliant {
                v = (v + self.contact_torque[j] * inv_b).clamp(-lim, lim);
            }
            let next = (*q + v * dt).clamp(limits.q_min[j], limits.q_max[j]);
            *qdot = (next - *q) / dt;
            *q = next;
        }
        self.steps += 1;
        // From the step count, so long runs do not accumulate rounding.
        self.time = self.steps as f64 * dt;
        self.update_geometry();
        self.render_due();
    }

    fn render_due(&mut self) {
        // Half a step of slack so a period that is a multiple of dt never slips a step.
        let slack = 0.5 * self.config.dt;
        if self
            .skin
            .as_ref()
            .is_some_and(|s| self.time + slack >= s.next_due)
        {
            self.render_skin();
        }
        if self
            .tof
            .as_ref()
            .is_some_and(|t| self.time + slack >= t.next_due)
        {
            self.render_tof();
        }
    }

    /// The latest skin frame (raw counts per taxel, global id order), if the simulator has a skin.
    pub fn tactile(&self) -> Option<SensorSample<'_, [u16]>> {
        self.skin.as_ref().map(|s| SensorSample {
            sequence: s.sequence,
            stamp: s.stamp,
            data: &s.raw[..],
        })
    }

    /// The latest ToF frame, if the simulator has ToF sensors.
    pub fn tof(&self) -> Option<TofSample<'_>> {
        self.tof.as_ref().map(|t| TofSample {
            sequence: t.sequence,
            stamp: t.stamp,
            distance_mm: &t.distance_mm,
            status: &t.status,
        })
    }

    /// Noise-free contact force per taxel at the current step, N (empty without a skin).
    pub fn taxel_forces(&self) -> &[f64] {
        self.skin.as_ref().map_or(&[], |s| &s.force)
    }

    /// World pose (base ← sensor) of ToF sensor `s` at the current step.
    ///
    /// # Panics
    /// If there is no ToF or `s` is out of range.
    pub fn tof_pose(&self, s: usize) -> Isometry3<f64> {
        let m = &self
            .tof
            .as_ref()
            .expect("simulator has no ToF sensors")
            .mounts[s];
        self.kin.frames()[m.link] * m.pose
    }

    /// Number of ToF sensors (0 without a ToF ring).
    pub fn tof_sensor_count(&self) -> usize {
        self.tof.as_ref().map_or(0, |t| t.mounts.len())
    }

    /// Ground truth at the current step.
    pub fn ground_truth(&self) -> GroundTruth {
        let mut gt = GroundTruth {
            time: self.time,
            min_ring_distance: f64::INFINITY,
            ..GroundTruth::default()
        };
        let bit = |l: usize| if l < 64 { 1u64 << l } else { 0 };
        let mut sensed = 0u64;
        if let Some(skin) = &self.skin {
            for i in 0..skin.force.len() {
                if skin.depth[i] > 0.0 {
                    gt.contact_force += skin.force[i];
                    gt.max_taxel_penetration = gt.max_taxel_penetration.max(skin.depth[i]);
                    sensed |= bit(skin.link[i]);
                }
            }
        }
        let mut touched = 0u64;
        let pieces = self
            .capsule_depth
            .iter()
            .zip(&self.body.capsules)
            .map(|(d, c)| (*d, c.link));
        let hulls = self
            .hull_depth
            .iter()
            .zip(&self.body.hulls)
            .map(|(d, h)| (*d, h.link));
        for (d, link) in pieces.chain(hulls) {
            if d > 0.0 {
                gt.max_body_penetration = gt.max_body_penetration.max(d);
                touched |= bit(link);
            }
        }
        gt.contact_links = sensed | touched;
        gt.unsensed_links = touched & !sensed;
        gt.in_contact = gt.contact_links != 0
            || gt.max_taxel_penetration > 0.0
            || gt.max_body_penetration > 0.0;
        if let Some(tof) = &self.tof {
            for m in &tof.mounts {
                let p = Point3::from((self.kin.frames()[m.link] * m.pose).translation.vector);
                for o in &self.obstacles {
                    gt.min_ring_distance = gt
                        .min_ring_distance
                        .min(o.shape.distance_to_point(&o.iso, &p, true));
                }
            }
        }
        gt
    }
}

#[cfg(test)]
mod tests;
