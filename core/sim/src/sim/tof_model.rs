//! The ToF model: each zone casts sub-rays against the boxes and the arm's
//! own collision geometry (capsules and mesh hulls) and reports the nearest perpendicular distance plus noise,
//! with the calibration's zone geometry, at the ring's rate.

use super::*;

pub(super) struct TofMount {
    pub(super) link: usize,
    pub(super) pose: Isometry3<f64>,
    pub(super) zones: usize,
    pub(super) max_range: f64,
    /// Sub-ray unit directions in the sensor frame, zone-major (`zones² · subrays²`).
    pub(super) dirs: std::ops::Range<usize>,
    /// Cosine and sine of the culling cone half-angle (the zone grid's diagonal).
    pub(super) cone_cos: f64,
    pub(super) cone_sin: f64,
    /// First zone in a frame.
    pub(super) offset: usize,
}

#[derive(Clone, Copy)]
pub(super) enum Target {
    Box(usize),
    Capsule(usize),
    Hull(usize),
}

pub(super) struct Tof {
    pub(super) mounts: Vec<TofMount>,
    pub(super) dirs: Vec<Vector3<f64>>,
    pub(super) subrays: usize,
    pub(super) distance_mm: Vec<u16>,
    pub(super) status: Vec<u8>,
    pub(super) targets: Vec<Target>,
    pub(super) sequence: u64,
    pub(super) stamp: f64,
    pub(super) next_due: f64,
}

impl Simulator {
    pub(super) fn build_tof(
        cal: &TofCalibration,
        links: usize,
        subrays: usize,
    ) -> Result<Tof, SimError> {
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

    pub(super) fn render_tof(&mut self) {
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
            for (k, h) in self.body.hulls.iter().enumerate() {
                let (c, r) = h.bounding_sphere();
                if visible(&(frames[h.link] * c), r) {
                    tof.targets.push(Target::Hull(k));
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
                            Target::Hull(k) => {
                                let h = &self.body.hulls[k];
                                let pose = &frames[h.link];
                                let (c, r) = h.bounding_sphere();
                                let c = pose * c;
                                let iso = Isometry3::translation(c.x, c.y, c.z);
                                if Ball::new(r).intersects_ray(&iso, &ray, t_max) {
                                    h.shape().cast_ray(pose, &ray, t_max, true)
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
}
