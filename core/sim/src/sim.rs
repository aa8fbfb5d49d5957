//! The lockstep simulator: integrates the commanded joint velocity, finds
//! taxel and capsule penetrations into the compliant boxes, and renders skin
//! and ToF frames at their own rates.
//!
//! Contact compliance (quasi-static; [`SimConfig::joint_damping`], infinite =
//! purely kinematic arm): the boxes push back. Every penetrating
//! capsule and taxel feels `f = stiffness · depth` along the box's outward
//! normal; the arm is a joint admittance with damping `b`
//! ([`SimConfig::joint_damping`]), so the applied velocity is
//! `q̇ = q̇_cmd + Σ J_p(point)ᵀ f / b`, clamped to the velocity limits. Obstacles
//! therefore impede and deviate the arm, and collisions the skin cannot sense
//! (capsules without taxels) still have a physical effect.
//!
//! Every geometric query goes through parry3d (cuboids, capsules, rays); the
//! only arithmetic done here is bounding-sphere culling and the sensor models.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use parry3d_f64::bounding_volume::{Aabb, BoundingVolume};
use parry3d_f64::query::epa::EPA;
use parry3d_f64::query::gjk::{self, CSOPoint, GJKResult, VoronoiSimplex};
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use parry3d_f64::shape::{Ball, Capsule, Cuboid};
use priostack_engine::perception::tof::zone_angle;
use priostack_engine::perception::{
    SkinCalibration, TOF_STATUS_NO_TARGET, TOF_STATUS_VALID, TofCalibration,
};
use priostack_engine::robot::{Kinematics, RobotModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::scene::Scene;

/// VL53L5CX status the simulator writes for a randomly dropped zone
/// ("range valid but no wrap-around check", not usable): any status other
/// than 5 or 9 is invalid for the perception.
pub const TOF_STATUS_DROPPED: u8 = 4;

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
            skin_sensitivity: 250.0,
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
    /// Deepest robot capsule penetration into a box, metres.
    pub max_capsule_penetration: f64,
    /// Whether any taxel or capsule is inside a box.
    pub in_contact: bool,
    /// Bit `l` set: link `l` has a taxel or capsule inside a box.
    pub contact_links: u64,
    /// Bit `l` set: a capsule of link `l` is inside a box but none of its taxels is (unsensed collision).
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

struct Obstacle {
    iso: Isometry3<f64>,
    shape: Cuboid,
    aabb: Aabb,
    /// Bounding sphere radius about `iso.translation`.
    radius: f64,
    stiffness: f64,
}

/// Taxels of one link, contiguous ids, with a link-frame bounding sphere for culling.
struct SkinGroup {
    link: usize,
    taxels: std::ops::Range<usize>,
    center: Point3<f64>,
    radius: f64,
}

struct Skin {
    link: Vec<usize>,
    position: Vec<Point3<f64>>,
    groups: Vec<SkinGroup>,
    neighbour_start: Vec<usize>,
    neighbour_ids: Vec<u32>,
    baseline: f64,
    min_raw: f64,
    max_raw: f64,
    depth: Vec<f64>,
    force: Vec<f64>,
    spread: Vec<f64>,
    raw: Vec<u16>,
    /// Taxels inside a box at the latest skin frame (capacity: all taxels).
    active: Vec<u32>,
    any_force: bool,
    sequence: u64,
    stamp: f64,
    next_due: f64,
}

struct TofMount {
    link: usize,
    pose: Isometry3<f64>,
    zones: usize,
    max_range: f64,
    /// Sub-ray unit directions in the sensor frame, zone-major (`zones² · subrays²`).
    dirs: std::ops::Range<usize>,
    /// Cosine and sine of the culling cone half-angle (the zone grid's diagonal).
    cone_cos: f64,
    cone_sin: f64,
    /// First zone in a frame.
    offset: usize,
}

#[derive(Clone, Copy)]
enum Target {
    Box(usize),
    Capsule(usize),
}

struct Tof {
    mounts: Vec<TofMount>,
    dirs: Vec<Vector3<f64>>,
    subrays: usize,
    distance_mm: Vec<u16>,
    status: Vec<u8>,
    targets: Vec<Target>,
    sequence: u64,
    stamp: f64,
    next_due: f64,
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
    capsules: Vec<(Point3<f64>, Point3<f64>, f64)>,
    capsule_depth: Vec<f64>,
    skin: Option<Skin>,
    tof: Option<Tof>,
    skin_rng: ChaCha8Rng,
    tof_rng: ChaCha8Rng,
    /// GJK/EPA workspaces kept across steps: parry's `query::contact` builds a
    /// fresh EPA (heap buffers) per deep-penetration query.
    simplex: VoronoiSimplex,
    epa: EPA,
    /// Joint torque of the capsule contacts at the current `q`, N·m.
    capsule_torque: Vec<f64>,
    /// Joint torque of all contacts applied during the last step, N·m.
    contact_torque: Vec<f64>,
    /// 3 × dof point Jacobian workspace, row-major.
    jac: Vec<f64>,
}

/// First hit (ray parameter, solid) of `ray` on the capsule `a`–`b` of radius `r`, within
/// `t_max`; `None` on a miss. Same result as parry's `Capsule::cast_ray`, which solves
/// it by GJK (≈ 1 µs, too slow for 2048 rays per ToF frame): a capsule is its two end
/// balls plus the side of the cylinder between them, and a ray meets that infinite
/// cylinder where its projection on the plane normal to the axis meets the radius-r
/// circle, so three analytic parry ball casts give the exact answer.
pub(crate) fn cast_capsule(
    a: &Point3<f64>,
    b: &Point3<f64>,
    r: f64,
    ray: &Ray,
    t_max: f64,
) -> Option<f64> {
    let ball = Ball::new(r);
    let ab = b - a;
    let len = ab.norm();
    let mut best: Option<f64> = None;
    let mut take = |t: Option<f64>| {
        if let Some(t) = t {
            best = Some(best.map_or(t, |b: f64| b.min(t)));
        }
    };
    if len > 1e-12 {
        let u = ab / len;
        let rel = ray.origin - a;
        let o_perp = rel - u * rel.dot(&u);
        let d_perp = ray.dir - u * ray.dir.dot(&u);
        let side = if d_perp.norm_squared() > 1e-24 {
            ball.cast_local_ray(&Ray::new(Point3::from(o_perp), d_perp), t_max, true)
        } else if o_perp.norm() <= r {
            Some(0.0)
        } else {
            None
        };
        // Only the part of the cylinder between the end balls belongs to the capsule.
        take(side.filter(|&t| (0.0..=len).contains(&(rel + ray.dir * t).dot(&u))));
    }
    take(ball.cast_ray(&Isometry3::translation(a.x, a.y, a.z), ray, t_max, true));
    take(ball.cast_ray(&Isometry3::translation(b.x, b.y, b.z), ray, t_max, true));
    best
}

/// A capsule's penetration into a box, base frame.
#[derive(Clone, Copy)]
struct Penetration {
    /// Depth, metres (≥ 0; 0 without overlap).
    depth: f64,
    /// Midpoint between the box surface point and the deepest capsule point.
    point: Point3<f64>,
    /// The box's outward unit normal there (the direction the box pushes the capsule).
    normal: Vector3<f64>,
}

const NO_PENETRATION: Penetration = Penetration {
    depth: 0.0,
    point: Point3::new(0.0, 0.0, 0.0),
    normal: Vector3::new(0.0, 0.0, 0.0),
};

/// Penetration of `cap` (base frame) into box `o`, by GJK and, when the shapes
/// overlap, EPA in the caller's workspaces (what `query::contact` does inside).
fn penetration(
    o: &Obstacle,
    cap: &Capsule,
    simplex: &mut VoronoiSimplex,
    epa: &mut EPA,
) -> Penetration {
    // Box frame ← base frame.
    let pos12 = o.iso.inverse();
    let dir = Unit::try_new(pos12.translation.vector, 1e-12).unwrap_or(Vector3::x_axis());
    simplex.reset(CSOPoint::from_shapes(&pos12, &o.shape, cap, &dir));
    let found = match gjk::closest_points(&pos12, &o.shape, cap, 0.0, true, simplex) {
        GJKResult::ClosestPoints(p1, p2, n) => Some((p1, p2, n)),
        GJKResult::Intersection => epa.closest_points(&pos12, &o.shape, cap, simplex),
        _ => None,
    };
    match found {
        // p1 (box surface), p2 (deepest capsule point) and n are in the box frame;
        // overlapping, p2 − p1 points into the box, against the outward normal n.
        Some((p1, p2, n)) => {
            let depth = -(p2 - p1).dot(&n);
            if depth > 0.0 {
                Penetration {
                    depth,
                    point: o.iso * nalgebra::center(&p1, &p2),
                    normal: o.iso.rotation * n.into_inner(),
                }
            } else {
                NO_PENETRATION
            }
        }
        None => NO_PENETRATION,
    }
}

/// Adds `J_p(point)ᵀ f` of a point on `link` to `tau`, `jac` being a 3 × dof workspace.
fn add_point_torque(
    kin: &Kinematics,
    model: &RobotModel,
    link: usize,
    point: &Point3<f64>,
    f: &Vector3<f64>,
    jac: &mut [f64],
    tau: &mut [f64],
) {
    let dof = tau.len();
    kin.point_jacobian(model, link, &point.coords, jac, dof, 1);
    for (j, t) in tau.iter_mut().enumerate() {
        *t += jac[j] * f.x + jac[dof + j] * f.y + jac[2 * dof + j] * f.z;
    }
}

fn box_iso(center: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(center[0], center[1], center[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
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
    /// renders the first skin and ToF frames (time 0).
    pub fn new(
        model: impl Into<Arc<RobotModel>>,
        scene: Scene,
        skin: Option<SkinCalibration>,
        tof: Option<TofCalibration>,
        start: usize,
        config: SimConfig,
    ) -> Result<Simulator, SimError> {
        let model = model.into();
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

        let ncaps = model.capsules().len();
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
            capsules: vec![(Point3::origin(), Point3::origin(), 0.0); ncaps],
            capsule_depth: vec![0.0; ncaps],
            skin,
            tof,
            skin_rng,
            tof_rng,
            simplex: VoronoiSimplex::new(),
            epa: EPA::new(),
            capsule_torque: vec![0.0; dof],
            contact_torque: vec![0.0; dof],
            jac: vec![0.0; 3 * dof],
        };
        sim.warm_up_epa();
        sim.update_geometry();
        sim.render_due();
        Ok(sim)
    }

    /// Grows the EPA buffers once, on deep overlaps in several directions, so the
    /// contacts met while stepping reuse them instead of allocating.
    fn warm_up_epa(&mut self) {
        let o = Obstacle {
            iso: Isometry3::identity(),
            shape: Cuboid::new(Vector3::new(0.1, 0.2, 0.3)),
            aabb: Aabb::new_invalid(),
            radius: 0.0,
            stiffness: 0.0,
        };
        for k in 0..32 {
            let a = k as f64 * 0.7;
            let u = Vector3::new(a.cos() * (0.3 * a).sin(), a.sin(), (0.3 * a).cos()).normalize();
            let c = Point3::new(
                0.02 * a.sin(),
                0.03 * (1.3 * a).cos(),
                0.05 * (0.7 * a).sin(),
            );
            let cap = Capsule::new(c - u * 0.1, c + u * 0.1, 0.02 + 0.002 * k as f64);
            penetration(&o, &cap, &mut self.simplex, &mut self.epa);
        }
    }

    fn build_skin(cal: &SkinCalibration, links: usize) -> Result<Skin, SimError> {
        let n = cal.len();
        let mut groups: Vec<SkinGroup> = Vec::new();
        for (id, t) in cal.taxels().iter().enumerate() {
            if t.link >= links {
                return Err(SimError::BadLink {
                    what: format!("skin \"{}\" taxel {id}", cal.name()),
                    link: t.link,
                    links,
                });
            }
            match groups.last_mut() {
                Some(g) if g.link == t.link => g.taxels.end = id + 1,
                _ => groups.push(SkinGroup {
                    link: t.link,
                    taxels: id..id + 1,
                    center: Point3::origin(),
                    radius: 0.0,
                }),
            }
        }
        for g in &mut groups {
            let ts = &cal.taxels()[g.taxels.clone()];
            let mean = ts.iter().map(|t| t.position).sum::<Vector3<f64>>() / ts.len() as f64;
            g.center = Point3::from(mean);
            g.radius = ts
                .iter()
                .map(|t| (t.position - mean).norm())
                .fold(0.0, f64::max);
        }
        let mut neighbour_start = Vec::with_capacity(n + 1);
        let mut neighbour_ids = Vec::new();
        neighbour_start.push(0);
        for id in 0..n {
            neighbour_ids.extend_from_slice(cal.neighbours(id));
            neighbour_start.push(neighbour_ids.len());
        }
        Ok(Skin {
            link: cal.taxels().iter().map(|t| t.link).collect(),
            position: cal
                .taxels()
                .iter()
                .map(|t| Point3::from(t.position))
                .collect(),
            groups,
            neighbour_start,
            neighbour_ids,
            baseline: f64::from(cal.baseline()),
            min_raw: f64::from(cal.min_raw()),
            max_raw: f64::from(cal.max_raw()),
            depth: vec![0.0; n],
            force: vec![0.0; n],
            spread: vec![0.0; n],
            raw: vec![cal.baseline(); n],
            active: Vec::with_capacity(n),
            any_force: false,
            sequence: 0,
            stamp: 0.0,
            next_due: 0.0,
        })
    }

    fn build_tof(cal: &TofCalibration, links: usize, subrays: usize) -> Result<Tof, SimError> {
        let mut mounts = Vec::with_capacity(cal.sensors().len());
        let mut dirs = Vec::new();
        for (s, sensor) in cal.sensors().iter().enumerate() {
            if sensor.link >= links {
                return Err(SimError::BadLink {
                    what: format!("ToF sensor \"{}\"", sensor.name),
                    link: sensor.link,
                    links,
                });
            }
            let zones = sensor.zones;
            let pitch = sensor.fov_deg.to_radians() / zones as f64;
            let first = dirs.len();
            for i in 0..zones {
                for j in 0..zones {
                    // Zone centres as the perception reads them; sub-rays split the zone evenly.
                    let ti = zone_angle(zones, sensor.fov_deg, i);
                    let tj = zone_angle(zones, sensor.fov_deg, j);
                    for a in 0..subrays {
                        for b in 0..subrays {
                            let off = |k: usize| (k as f64 + 0.5) / subrays as f64 - 0.5;
                            let ai = ti + off(a) * pitch;
                            let aj = tj + off(b) * pitch;
                            dirs.push(Vector3::new(ai.tan(), aj.tan(), 1.0).normalize());
                        }
                    }
                }
            }
            let half = sensor.fov_deg.to_radians() / 2.0;
            let diag = (2.0f64.sqrt() * half.tan()).atan();
            mounts.push(TofMount {
                link: sensor.link,
                pose: sensor.pose,
                zones,
                max_range: sensor.max_range,
                dirs: first..dirs.len(),
                cone_cos: diag.cos(),
                cone_sin: diag.sin(),
                offset: cal.zone_offset(s),
            });
        }
        let total = cal.total_zones();
        let targets = Vec::with_capacity(64);
        Ok(Tof {
            mounts,
            dirs,
            subrays,
            distance_mm: vec![0; total],
            status: vec![TOF_STATUS_NO_TARGET; total],
            targets,
            sequence: 0,
            stamp: 0.0,
            next_due: 0.0,
        })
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

    /// Contact torque at the current `q`: the capsules' (from the last geometry
    /// update) plus that of the taxels inside a box at the latest skin frame, whose
    /// depths are re-evaluated here. Re-evaluating them every step matters: a
    /// force held over a 50 ms skin period would push the arm far past the box
    /// surface and chatter; the skin frame only decides which taxels to look at
    /// (a taxel entering a box between frames is caught by its capsule meanwhile).
    fn update_contact_torque(&mut self) {
        self.contact_torque.copy_from_slice(&self.capsule_torque);
        let Some(skin) = &self.skin else { return };
        let frames = self.kin.frames();
        for &i in &skin.active {
            let i = i as usize;
            let link = skin.link[i];
            let p = frames[link] * skin.position[i];
            let mut f = Vector3::zeros();
            for o in &self.obstacles {
                if !o.aabb.contains_local_point(&p) {
                    continue;
                }
                let proj = o.shape.project_point(&o.iso, &p, false);
                if proj.is_inside {
                    // proj.point − p: depth times the outward normal at the nearest face.
                    f += (proj.point - p) * o.stiffness;
                }
            }
            if f != Vector3::zeros() {
                add_point_torque(
                    &self.kin,
                    &self.model,
                    link,
                    &p,
                    &f,
                    &mut self.jac,
                    &mut self.contact_torque,
                );
            }
        }
    }

    /// Frames, capsules, capsule penetrations and (compliance on) their joint torque
    /// at the current `q`.
    fn update_geometry(&mut self) {
        self.kin.update(&self.model, &self.q);
        self.kin.world_capsules(&self.model, &mut self.capsules);
        let compliant = self.compliant();
        self.capsule_torque.fill(0.0);
        for (k, (c, depth)) in self
            .capsules
            .iter()
            .zip(self.capsule_depth.iter_mut())
            .enumerate()
        {
            *depth = 0.0;
            let cap = Capsule::new(c.0, c.1, c.2);
            let aabb = cap.aabb(&Isometry3::identity());
            for o in &self.obstacles {
                if !aabb.intersects(&o.aabb) {
                    continue;
                }
                let pen = penetration(o, &cap, &mut self.simplex, &mut self.epa);
                *depth = depth.max(pen.depth);
                if compliant && pen.depth > 0.0 {
                    let f = pen.normal * (o.stiffness * pen.depth);
                    add_point_torque(
                        &self.kin,
                        &self.model,
                        self.model.capsules()[k].link,
                        &pen.point,
                        &f,
                        &mut self.jac,
                        &mut self.capsule_torque,
                    );
                }
            }
        }
    }

    /// Taxel depths and forces at the current `q`. Run at skin frame times only: a
    /// skin in contact costs tens of µs, and the skin reports at 20 Hz anyway.
    fn update_taxels(&mut self) {
        if let Some(skin) = &mut self.skin {
            skin.any_force = false;
            skin.active.clear();
            let frames = self.kin.frames();
            for g in &skin.groups {
                let f = &frames[g.link];
                let center = f * g.center;
                let near: bool = self
                    .obstacles
                    .iter()
                    .any(|o| o.aabb.distance_to_local_point(&center, true) <= g.radius);
                let range = g.taxels.clone();
                if !near {
                    skin.depth[range.clone()].fill(0.0);
                    skin.force[range].fill(0.0);
                    continue;
                }
                for i in range {
                    let p = f * skin.position[i];
                    let mut depth: f64 = 0.0;
                    let mut force = 0.0;
                    let stiffening = self.config.skin_stiffening;
                    for o in &self.obstacles {
                        if !o.aabb.contains_local_point(&p) {
                            continue;
                        }
                        let proj = o.shape.project_point(&o.iso, &p, false);
                        if proj.is_inside {
                            let d = (proj.point - p).norm();
                            depth = depth.max(d);
                            force += o.stiffness * d * (1.0 + d / stiffening);
                        }
                    }
                    skin.depth[i] = depth;
                    skin.force[i] = force;
                    if depth > 0.0 {
                        // Within the capacity (all taxels): never reallocates.
                        skin.active.push(i as u32);
                    }
                    skin.any_force |= force > 0.0;
                }
            }
        }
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

    fn render_skin(&mut self) {
        self.update_taxels();
        let Some(skin) = &mut self.skin else { return };
        if skin.any_force {
            // A taxel keeps (1 − spread) of its force and shares the rest equally with
            // its neighbours, so the total is conserved and a contact widens by one ring.
            let spread = self.config.skin_spread;
            for i in 0..skin.force.len() {
                let nb = &skin.neighbour_ids[skin.neighbour_start[i]..skin.neighbour_start[i + 1]];
                let keep = if nb.is_empty() { 1.0 } else { 1.0 - spread };
                skin.spread[i] = keep * skin.force[i];
            }
            for i in 0..skin.force.len() {
                let nb = &skin.neighbour_ids[skin.neighbour_start[i]..skin.neighbour_start[i + 1]];
                if nb.is_empty() || skin.force[i] == 0.0 {
                    continue;
                }
                let share = spread * skin.force[i] / nb.len() as f64;
                for &j in nb {
                    skin.spread[j as usize] += share;
                }
            }
        } else {
            skin.spread.fill(0.0);
        }
        let sigma = self.config.tactile_noise_sigma;
        let gain = self.config.skin_sensitivity;
        for (raw, &f) in skin.raw.iter_mut().zip(&skin.spread) {
            let noise: f64 = self.skin_rng.sample(StandardNormal);
            let v = skin.baseline + gain * f + sigma * noise;
            *raw = v.round().clamp(skin.min_raw, skin.max_raw) as u16;
        }
        skin.stamp = self.time;
        if self.steps > 0 || skin.sequence > 0 {
            skin.sequence += 1;
        }
        skin.next_due += 1.0 / self.config.skin_rate_hz;
    }

    fn render_tof(&mut self) {
        let Some(tof) = &mut self.tof else { return };
        let frames = self.kin.frames();
        let sigma = self.config.tof_noise_sigma;
        let dropout = self.config.tof_dropout;
        let per_zone = tof.subrays * tof.subrays;
        for m in &tof.mounts {
            let pose = frames[m.link] * m.pose;
            let origin = Point3::from(pose.translation.vector);
            let axis = pose.rotation * Vector3::z();
            // Cull targets whose bounding sphere is behind, beyond range or outside the view cone.
            let visible = |center: &Point3<f64>, radius: f64| {
                let v = center - origin;
                let dist = v.norm();
                if dist <= radius {
                    return true;
                }
                if dist - radius > m.max_range {
                    return false;
                }
                // Angle(v, axis) ≤ cone + asin(radius/dist), compared through cosines.
                let s = radius / dist;
                let c = (1.0 - s * s).sqrt();
                let limit_cos = m.cone_cos * c - m.cone_sin * s;
                v.dot(&axis) >= dist * limit_cos
            };
            tof.targets.clear();
            for (k, o) in self.obstacles.iter().enumerate() {
                if visible(&Point3::from(o.iso.translation.vector), o.radius) {
                    tof.targets.push(Target::Box(k));
                }
            }
            for (k, c) in self.capsules.iter().enumerate() {
                let mid = nalgebra::center(&c.0, &c.1);
                if visible(&mid, (c.1 - c.0).norm() / 2.0 + c.2) {
                    tof.targets.push(Target::Capsule(k));
                }
            }
            for zone in 0..m.zones * m.zones {
                let mut best = f64::INFINITY;
                for d in &tof.dirs[m.dirs.start + zone * per_zone..][..per_zone] {
                    let ray = Ray::new(origin, pose.rotation * d);
                    // Perpendicular range max_range ⇔ ray length max_range / cos.
                    let mut t_max = m.max_range / d.z;
                    for target in &tof.targets {
                        let hit = match *target {
                            Target::Box(k) => {
                                let o = &self.obstacles[k];
                                o.shape.cast_ray(&o.iso, &ray, t_max, true)
                            }
                            Target::Capsule(k) => {
                                let c = &self.capsules[k];
                                // Reject on the bounding ball first: one cast instead of three.
                                let mid = nalgebra::center(&c.0, &c.1);
                                let bound = Ball::new((c.1 - c.0).norm() / 2.0 + c.2);
                                let iso = Isometry3::translation(mid.x, mid.y, mid.z);
                                if bound.intersects_ray(&iso, &ray, t_max) {
                                    cast_capsule(&c.0, &c.1, c.2, &ray, t_max)
                                } else {
                                    None
                                }
                            }
                        };
                        if let Some(t) = hit {
                            t_max = t;
                            best = best.min(t * d.z);
                        }
                    }
                }
                let slot = m.offset + zone;
                // Draw both numbers for every zone so the random stream does not depend on hits.
                let noise: f64 = self.tof_rng.sample(StandardNormal);
                let drop = self.tof_rng.random::<f64>() < dropout;
                if best <= m.max_range {
                    let mm = ((best + sigma * noise) * 1000.0)
                        .round()
                        .clamp(0.0, 65535.0);
                    tof.distance_mm[slot] = mm as u16;
                    tof.status[slot] = if drop {
                        TOF_STATUS_DROPPED
                    } else {
                        TOF_STATUS_VALID
                    };
                } else {
                    tof.distance_mm[slot] = 0;
                    tof.status[slot] = TOF_STATUS_NO_TARGET;
                }
            }
        }
        tof.stamp = self.time;
        if self.steps > 0 || tof.sequence > 0 {
            tof.sequence += 1;
        }
        tof.next_due += 1.0 / self.config.tof_rate_hz;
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
        for (k, &d) in self.capsule_depth.iter().enumerate() {
            if d > 0.0 {
                gt.max_capsule_penetration = gt.max_capsule_penetration.max(d);
                touched |= bit(self.model.capsules()[k].link);
            }
        }
        gt.contact_links = sensed | touched;
        gt.unsensed_links = touched & !sensed;
        gt.in_contact = gt.contact_links != 0
            || gt.max_taxel_penetration > 0.0
            || gt.max_capsule_penetration > 0.0;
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
#[path = "sim_tests.rs"]
mod tests;
