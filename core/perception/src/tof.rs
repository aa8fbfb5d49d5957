//! ToF zones → obstacles (paper Section II-B, eq. 1).
//!
//! Per frame: every zone with a valid status and a distance within the
//! sensor's range becomes a point (zone geometry in [`zone_point`]); points
//! farther than `d̄` (Euclidean, from the sensor origin) are dropped, then
//! points on the robot's own body (within `self_filter_margin` of any piece
//! of its collision geometry, a [`Body`]: the convex hulls of its collision
//! meshes and boxes, and its capsules); the rest is clustered with [`Dbscan`]. Each cluster
//! gives an obstacle: centroid `x_o`, the position `x_p` of the sensor closest
//! to it among all sensors, and `d = x_o − x_p`. Noise points are ignored.

use nalgebra::{Isometry3, Point3, Vector3};
use priostack_abi::PsObstacle;

use crate::{PerceptionError, TofCalibration, TofFrameRef, dbscan::Dbscan, tof_status_is_valid};
use priostack_geometry::Body;
pub use priostack_geometry::segment_distance_squared;

/// Angle (radians) of zone row/column `k` from the sensor axis:
/// `(k − (zones−1)/2)·(fov/zones)`.
#[inline]
pub fn zone_angle(zones: usize, fov_deg: f64, k: usize) -> f64 {
    ((k as f64 - (zones as f64 - 1.0) / 2.0) * fov_deg / zones as f64).to_radians()
}

/// Point of zone (`i` = row, `j` = column) at perpendicular distance `d`, in
/// the sensor frame: `(d·tan θ_i, d·tan θ_j, d)`.
#[inline]
pub fn zone_point(zones: usize, fov_deg: f64, i: usize, j: usize, d: f64) -> Vector3<f64> {
    Vector3::new(
        d * zone_angle(zones, fov_deg, i).tan(),
        d * zone_angle(zones, fov_deg, j).tan(),
        d,
    )
}

/// Unit ray direction through the centre of zone (`i`, `j`), sensor frame. A
/// target at range `r` along it reads `d = r·direction.z`.
#[inline]
pub fn zone_direction(zones: usize, fov_deg: f64, i: usize, j: usize) -> Vector3<f64> {
    zone_point(zones, fov_deg, i, j, 1.0).normalize()
}

/// Obstacle extraction parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TofParams {
    /// `d̄`: points farther than this from their sensor are dropped, m (> 0).
    pub max_distance: f64,
    /// DBSCAN neighbourhood radius, m (finite, > 0).
    pub eps: f64,
    /// DBSCAN core-point count, the point itself included.
    pub min_points: usize,
    /// Self filter: a point within this distance of the robot's collision
    /// geometry is the robot's, m (finite, ≥ 0).
    pub self_filter_margin: f64,
}

impl Default for TofParams {
    /// The paper's values: d̄ = 0.3 m, DBSCAN 5 cm with 3 points, 2 cm margin.
    fn default() -> Self {
        TofParams {
            max_distance: 0.3,
            eps: 0.05,
            min_points: 3,
            self_filter_margin: 0.02,
        }
    }
}

impl TofParams {
    fn check(&self) -> Result<(), PerceptionError> {
        let bad = |name, value, rule| Err(PerceptionError::InvalidParam { name, value, rule });
        if self.max_distance.is_nan() || self.max_distance <= 0.0 {
            return bad("max_distance", self.max_distance, "> 0");
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return bad("eps", self.eps, "finite and > 0");
        }
        if !(self.self_filter_margin.is_finite() && self.self_filter_margin >= 0.0) {
            return bad(
                "self_filter_margin",
                self.self_filter_margin,
                "finite and >= 0",
            );
        }
        Ok(())
    }
}

#[derive(Clone, Debug)]
struct Sensor {
    link: usize,
    pose: Isometry3<f64>,
    max_range: f64,
    zones: std::ops::Range<usize>,
}

/// What became of one zone of the last frame ([`ObstacleExtractor::zone_fates`]),
/// for viewers: the order of the filters in the module docs. The values are
/// the `fate` codes of the Foxglove view's point clouds (`docs/FOXGLOVE.md`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(u8)]
pub enum ZoneFate {
    /// Kept, and part of an obstacle cluster.
    Obstacle = 0,
    /// Kept, but DBSCAN noise: no obstacle.
    Noise = 1,
    /// Beyond `d̄` or the sensor's range.
    Beyond = 2,
    /// On the robot's own body (the self filter).
    OnRobot = 3,
    /// Invalid status, or a non-finite point.
    #[default]
    Invalid = 4,
}

/// Turns ToF frames into obstacles; all buffers sized at construction.
#[derive(Clone, Debug)]
pub struct ObstacleExtractor {
    params: TofParams,
    sensors: Vec<Sensor>,
    // Per zone of the frame: (tan θ_i, tan θ_j, 1), the point at d = 1.
    unit: Vec<Vector3<f64>>,
    links_needed: usize,
    sensor_position: Vec<Point3<f64>>,
    points: Vec<Point3<f64>>,
    labels: Vec<i32>,
    // Per zone of the last frame: its point (base frame, at the reported
    // distance whatever the status) and its fate; per kept point, its zone.
    zone_points: Vec<Point3<f64>>,
    zone_fates: Vec<ZoneFate>,
    point_zone: Vec<usize>,
    dbscan: Dbscan,
    sum: Vec<Vector3<f64>>,
    count: Vec<u32>,
}

impl ObstacleExtractor {
    /// Builds the extractor for one ToF calibration; at most
    /// `calib.total_zones()` points per frame.
    pub fn new(calib: &TofCalibration, params: TofParams) -> Self {
        let total = calib.total_zones();
        let mut unit = Vec::with_capacity(total);
        let sensors = calib
            .sensors()
            .iter()
            .enumerate()
            .map(|(s, t)| {
                for i in 0..t.zones {
                    for j in 0..t.zones {
                        unit.push(zone_point(t.zones, t.fov_deg, i, j, 1.0));
                    }
                }
                Sensor {
                    link: t.link,
                    pose: t.pose,
                    max_range: t.max_range,
                    zones: calib.zone_offset(s)..calib.zone_offset(s + 1),
                }
            })
            .collect::<Vec<_>>();
        Self {
            params,
            links_needed: sensors.iter().map(|s| s.link + 1).max().unwrap_or(0),
            sensor_position: Vec::with_capacity(sensors.len()),
            sensors,
            unit,
            points: Vec::with_capacity(total),
            labels: vec![0; total],
            zone_points: vec![Point3::origin(); total],
            zone_fates: vec![ZoneFate::Invalid; total],
            point_zone: Vec::with_capacity(total),
            dbscan: Dbscan::new(total),
            sum: vec![Vector3::zeros(); total],
            count: vec![0; total],
        }
    }

    /// Upper bound on the obstacles of one frame (every point its own
    /// cluster): the capacity `process` requires of its output `Vec`.
    pub fn max_obstacles(&self) -> usize {
        self.unit.len()
    }

    /// An empty output `Vec` with [`max_obstacles`](Self::max_obstacles) capacity.
    pub fn new_output(&self) -> Vec<PsObstacle> {
        Vec::with_capacity(self.max_obstacles())
    }

    /// Zones per frame (= expected length of both frame arrays).
    pub fn total_zones(&self) -> usize {
        self.unit.len()
    }

    /// The parameters.
    pub fn params(&self) -> TofParams {
        self.params
    }

    /// The points of the last frame that passed the range, `d̄` and self
    /// filters (base frame), in frame order.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// DBSCAN label of each of [`points`](Self::points) (−1 = noise).
    pub fn labels(&self) -> &[i32] {
        &self.labels[..self.points.len()]
    }

    /// Every zone's point in the last frame (base frame, at its reported
    /// distance, whatever its status), in frame order.
    pub fn zone_points(&self) -> &[Point3<f64>] {
        &self.zone_points
    }

    /// What became of every zone of the last frame, in frame order.
    pub fn zone_fates(&self) -> &[ZoneFate] {
        &self.zone_fates
    }

    /// Each sensor's link and mount pose (link ← sensor), in calibration order.
    pub fn sensor_mounts(&self) -> impl Iterator<Item = (usize, Isometry3<f64>)> + '_ {
        self.sensors.iter().map(|s| (s.link, s.pose))
    }

    /// Extracts the obstacles of `frame` into `out` (cleared first; never
    /// grown) and returns their number, in cluster order (by lowest point
    /// index). `link_frames[l]` is base ← link `l`; `body` is the robot's
    /// collision geometry for the self filter.
    pub fn process(
        &mut self,
        frame: TofFrameRef<'_>,
        link_frames: &[Isometry3<f64>],
        body: &Body,
        out: &mut Vec<PsObstacle>,
    ) -> Result<usize, PerceptionError> {
        self.params.check()?;
        let total = self.unit.len();
        for (what, got) in [
            ("ToF distance_mm", frame.distance_mm.len()),
            ("ToF status", frame.status.len()),
        ] {
            if got != total {
                return Err(PerceptionError::FrameLength {
                    what,
                    expected: total,
                    got,
                });
            }
        }
        if link_frames.len() < self.links_needed {
            return Err(PerceptionError::MissingLinkFrame {
                what: "ToF sensor",
                link: self.links_needed - 1,
                frames: link_frames.len(),
            });
        }
        if body.links_needed() > link_frames.len() {
            return Err(PerceptionError::MissingLinkFrame {
                what: "collision geometry",
                link: body.links_needed() - 1,
                frames: link_frames.len(),
            });
        }
        if out.capacity() < total {
            return Err(PerceptionError::OutputCapacity {
                capacity: out.capacity(),
                needed: total,
            });
        }
        out.clear();
        self.points.clear();
        self.point_zone.clear();
        self.sensor_position.clear();

        let d_bar2 = self.params.max_distance * self.params.max_distance;
        for s in &self.sensors {
            let pose = link_frames[s.link] * s.pose;
            self.sensor_position
                .push(Point3::from(pose.translation.vector));
            for z in s.zones.clone() {
                let d = f64::from(frame.distance_mm[z]) * 1e-3;
                let local = self.unit[z] * d;
                let p = pose * Point3::from(local);
                self.zone_points[z] = p;
                self.zone_fates[z] = if !tof_status_is_valid(frame.status[z])
                    || !p.coords.iter().all(|x| x.is_finite())
                {
                    ZoneFate::Invalid
                } else if d > s.max_range || local.norm_squared() > d_bar2 {
                    ZoneFate::Beyond
                } else {
                    self.points.push(p);
                    self.point_zone.push(z);
                    ZoneFate::Noise
                };
            }
        }

        let margin = self.params.self_filter_margin;
        let mut w = 0;
        for k in 0..self.points.len() {
            let p = self.points[k];
            let z = self.point_zone[k];
            if body.within(link_frames, &p, margin) {
                self.zone_fates[z] = ZoneFate::OnRobot;
            } else {
                self.points[w] = p;
                self.point_zone[w] = z;
                w += 1;
            }
        }
        self.points.truncate(w);
        self.point_zone.truncate(w);

        let labels = &mut self.labels[..w];
        let clusters = self.dbscan.run(
            &self.points,
            self.params.eps,
            self.params.min_points,
            labels,
        );
        self.sum[..clusters].fill(Vector3::zeros());
        self.count[..clusters].fill(0);
        for ((p, &l), &z) in self.points.iter().zip(labels.iter()).zip(&self.point_zone) {
            if l >= 0 {
                self.zone_fates[z] = ZoneFate::Obstacle;
                self.sum[l as usize] += p.coords;
                self.count[l as usize] += 1;
            }
        }
        for c in 0..clusters {
            let centroid = Point3::from(self.sum[c] / f64::from(self.count[c]));
            // Nearest sensor among all sensors, ties to the lowest index.
            let mut best = 0;
            let mut best_d2 = f64::INFINITY;
            for (s, x) in self.sensor_position.iter().enumerate() {
                let d2 = (centroid - x).norm_squared();
                if d2 < best_d2 {
                    best = s;
                    best_d2 = d2;
                }
            }
            let xp = self.sensor_position[best];
            let d = centroid - xp;
            debug_assert!(out.len() < out.capacity());
            out.push(PsObstacle {
                sensor_link: self.sensors[best].link as u32,
                sensor: best as u32,
                centroid: [centroid.x, centroid.y, centroid.z],
                sensor_position: [xp.x, xp.y, xp.z],
                distance: [d.x, d.y, d.z],
                points: self.count[c],
                reserved: 0,
            });
        }
        Ok(out.len())
    }
}

#[cfg(test)]
#[path = "tof_tests.rs"]
mod tests;
