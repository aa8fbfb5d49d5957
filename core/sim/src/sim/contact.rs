//! Contact physics of the simulator: penetrations of taxels and of the
//! arm's collision pieces (capsules, mesh hulls) into the compliant boxes
//! (parry3d GJK/EPA), their joint torques through the point Jacobians, and
//! capsule ray casts for the ToF model.

use super::*;

pub(super) struct Obstacle {
    pub(super) iso: Isometry3<f64>,
    pub(super) shape: Cuboid,
    pub(super) aabb: Aabb,
    /// Bounding sphere radius about `iso.translation`.
    pub(super) radius: f64,
    pub(super) stiffness: f64,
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
pub(super) struct Penetration {
    /// Depth, metres (≥ 0; 0 without overlap).
    pub(super) depth: f64,
    /// Midpoint between the box surface point and the deepest capsule point.
    pub(super) point: Point3<f64>,
    /// The box's outward unit normal there (the direction the box pushes the capsule).
    pub(super) normal: Vector3<f64>,
}

pub(super) const NO_PENETRATION: Penetration = Penetration {
    depth: 0.0,
    point: Point3::new(0.0, 0.0, 0.0),
    normal: Vector3::new(0.0, 0.0, 0.0),
};

/// Penetration of `shape` (placed by `pose`, base ← shape) into box `o`, by
/// GJK and, when the shapes overlap, EPA in the caller's workspaces (what
/// `query::contact` does inside).
pub(super) fn penetration<S: SupportMap>(
    o: &Obstacle,
    shape: &S,
    pose: &Isometry3<f64>,
    simplex: &mut VoronoiSimplex,
    epa: &mut EPA,
) -> Penetration {
    // Box frame ← shape frame.
    let pos12 = o.iso.inverse() * pose;
    let dir = Unit::try_new(pos12.translation.vector, 1e-12).unwrap_or(Vector3::x_axis());
    simplex.reset(CSOPoint::from_shapes(&pos12, &o.shape, shape, &dir));
    let found = match gjk::closest_points(&pos12, &o.shape, shape, 0.0, true, simplex) {
        GJKResult::ClosestPoints(p1, p2, n) => Some((p1, p2, n)),
        GJKResult::Intersection => epa.closest_points(&pos12, &o.shape, shape, simplex),
        _ => None,
    };
    match found {
        // p1 (box surface), p2 (deepest point of the shape) and n are in the box
        // frame; overlapping, p2 − p1 points into the box, against the outward normal n.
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

/// What the boxes do to the arm's collision pieces at one `q`: the
/// workspaces and the torque sum, borrowed from the simulator.
struct PushBack<'a> {
    obstacles: &'a [Obstacle],
    kin: &'a Kinematics,
    model: &'a RobotModel,
    compliant: bool,
    simplex: &'a mut VoronoiSimplex,
    epa: &'a mut EPA,
    jac: &'a mut [f64],
    tau: &'a mut [f64],
}

impl PushBack<'_> {
    /// Deepest penetration of `shape` (placed by `pose`, on `link`) into any
    /// box; with compliance on, each box's push-back `k·depth` along its
    /// normal is added to the torque.
    fn piece<S: SupportMap + Shape>(
        &mut self,
        shape: &S,
        pose: &Isometry3<f64>,
        link: usize,
    ) -> f64 {
        let aabb = shape.compute_aabb(pose);
        let mut deepest: f64 = 0.0;
        for o in self.obstacles {
            if !aabb.intersects(&o.aabb) {
                continue;
            }
            let pen = penetration(o, shape, pose, self.simplex, self.epa);
            deepest = deepest.max(pen.depth);
            if self.compliant && pen.depth > 0.0 {
                let f = pen.normal * (o.stiffness * pen.depth);
                add_point_torque(
                    self.kin, self.model, link, &pen.point, &f, self.jac, self.tau,
                );
            }
        }
        deepest
    }
}

/// Adds `J_p(point)ᵀ f` of a point on `link` to `tau`, `jac` being a 3 × dof workspace.
pub(super) fn add_point_torque(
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

pub(super) fn box_iso(center: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(center[0], center[1], center[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

impl Simulator {
    /// Contact torque at the current `q`: the capsules' (from the last geometry
    /// update) plus that of the taxels inside a box at the latest skin frame, whose
    /// depths are re-evaluated here. Re-evaluating them every step matters: a
    /// force held over a 50 ms skin period would push the arm far past the box
    /// surface and chatter; the skin frame only decides which taxels to look at
    /// (a taxel entering a box between frames is caught by its capsule meanwhile).
    pub(super) fn update_contact_torque(&mut self) {
        self.contact_torque.copy_from_slice(&self.body_torque);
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

    /// Frames, capsules, the collision pieces' penetrations and (compliance on)
    /// their joint torque at the current `q`.
    pub(super) fn update_geometry(&mut self) {
        self.kin.update(&self.model, &self.q);
        let frames = self.kin.frames();
        for (slot, c) in self.capsules.iter_mut().zip(&self.body.capsules) {
            let (a, b) = c.segment_in(&frames[c.link]);
            *slot = (a, b, c.radius);
        }
        self.body_torque.fill(0.0);
        let mut push = PushBack {
            obstacles: &self.obstacles,
            kin: &self.kin,
            model: &self.model,
            compliant: self.compliant(),
            simplex: &mut self.simplex,
            epa: &mut self.epa,
            jac: &mut self.jac,
            tau: &mut self.body_torque,
        };
        let identity = Isometry3::identity();
        for ((c, piece), depth) in self
            .capsules
            .iter()
            .zip(&self.body.capsules)
            .zip(self.capsule_depth.iter_mut())
        {
            let cap = Capsule::new(c.0, c.1, c.2);
            *depth = push.piece(&cap, &identity, piece.link);
        }
        for (h, depth) in self.body.hulls.iter().zip(self.hull_depth.iter_mut()) {
            let pose = self.kin.frames()[h.link];
            *depth = push.piece(h.shape(), &pose, h.link);
        }
    }

    /// Taxel depths and forces at the current `q`. Run at skin frame times only: a
    /// skin in contact costs tens of µs, and the skin reports at 20 Hz anyway.
    pub(super) fn update_taxels(&mut self) {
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

    /// Grows the EPA buffers once, on deep overlaps in several directions, so the
    /// contacts met while stepping reuse them instead of allocating.
    pub(super) fn warm_up_epa(&mut self) {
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
            penetration(
                &o,
                &cap,
                &Isometry3::identity(),
                &mut self.simplex,
                &mut self.epa,
            );
        }
    }
}
