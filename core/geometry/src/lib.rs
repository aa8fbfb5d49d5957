//! The collision geometry of a robot's links, in link frames: what the robot
//! model reads from a URDF, what perception's ToF self filter tests points
//! against, and what the simulator casts rays at. It sits below all three so
//! that none of them depends on another for it.
//!
//! A link's geometry is a set of pieces: [`Capsule`]s (URDF spheres,
//! cylinders and capsules) and [`ConvexHull`]s (URDF meshes and boxes); a
//! [`Body`] is all pieces of a robot. Everything built here is built once,
//! at start-up; the queries ([`Body::within`], [`Body::distance`]) read it and
//! allocate nothing.

#![deny(missing_docs)]

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::ConvexPolyhedron;

/// A collision capsule rigidly attached to a link: the segment `a`–`b` (link
/// frame, metres) swept by a sphere of `radius`.
#[derive(Clone, Debug, PartialEq)]
pub struct Capsule {
    /// Link index (as in the robot model's link list).
    pub link: usize,
    /// First sphere centre, link frame.
    pub a: Vector3<f64>,
    /// Second sphere centre, link frame.
    pub b: Vector3<f64>,
    /// Radius, metres.
    pub radius: f64,
}

impl Capsule {
    /// The segment's end points in the base frame, given base ← link.
    pub fn segment_in(&self, link_frame: &Isometry3<f64>) -> (Point3<f64>, Point3<f64>) {
        (
            link_frame * Point3::from(self.a),
            link_frame * Point3::from(self.b),
        )
    }
}

/// Squared distance from `p` to the segment `a`–`b` (exact; `a = b` allowed).
pub fn segment_distance_squared(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm_squared()
}

/// Most vertices one convex piece may be built from. Collision meshes are a
/// few hundred vertices; a visual mesh named as collision can be millions,
/// whose hull would take seconds at start-up and gain nothing.
pub const HULL_MAX_POINTS: usize = 1 << 20;

/// Why a set of points gives no convex piece.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum HullError {
    /// Fewer than four points.
    #[error("{0} vertices; a solid needs at least 4")]
    TooFewPoints(usize),
    /// More than [`HULL_MAX_POINTS`].
    #[error("{0} vertices, more than the {HULL_MAX_POINTS} a collision piece may have")]
    TooManyPoints(usize),
    /// A coordinate is NaN or infinite.
    #[error("vertex {0} is not finite")]
    NotFinite(usize),
    /// All points lie on a plane or a line (no volume).
    #[error("the vertices are flat (on a plane or a line, {0:.1e} m thick): no volume")]
    Flat(f64),
    /// parry3d could not build the hull.
    #[error("no convex hull: {0}")]
    Hull(String),
}

/// A convex collision piece rigidly attached to a link: the convex hull of a
/// collision mesh (or a box's eight corners), link frame, metres.
#[derive(Clone, Debug)]
pub struct ConvexHull {
    /// Link index (as in the robot model's link list).
    pub link: usize,
    shape: ConvexPolyhedron,
    /// Per face: outward unit normal `n` and offset `d`; inside ⇔ `n·p ≤ d` for all.
    planes: Vec<(Vector3<f64>, f64)>,
    center: Point3<f64>,
    radius: f64,
    /// Radius of a ball about `center` inside the hull (0 if `center` is not
    /// inside): points in it are inside without testing every face.
    inner: f64,
}

impl ConvexHull {
    /// The convex hull of `points` (link frame) on `link`.
    pub fn from_points(link: usize, points: &[Point3<f64>]) -> Result<ConvexHull, HullError> {
        if points.len() < 4 {
            return Err(HullError::TooFewPoints(points.len()));
        }
        if points.len() > HULL_MAX_POINTS {
            return Err(HullError::TooManyPoints(points.len()));
        }
        if let Some(k) = points
            .iter()
            .position(|p| !p.coords.iter().all(|x| x.is_finite()))
        {
            return Err(HullError::NotFinite(k));
        }
        // parry's hull asserts on flat input rather than failing, so flat input
        // is refused here first: the thickness is the largest distance of any
        // point from the plane of three far-apart points.
        let thickness = flatness(points);
        let size = points
            .iter()
            .map(|p| (p - points[0]).norm())
            .fold(0.0, f64::max);
        if thickness <= 1e-9 * size.max(1e-9) {
            return Err(HullError::Flat(thickness));
        }
        let (vertices, indices) = parry3d_f64::transformation::try_convex_hull(points)
            .map_err(|e| HullError::Hull(format!("{e:?}")))?;
        let shape = ConvexPolyhedron::from_convex_mesh(vertices, &indices)
            .ok_or_else(|| HullError::Hull("the hull is not a closed convex mesh".into()))?;
        let planes: Vec<(Vector3<f64>, f64)> = shape
            .faces()
            .iter()
            .map(|f| {
                let v = shape.vertices_adj_to_face()[f.first_vertex_or_edge as usize];
                let n = f.normal.into_inner();
                (n, n.dot(&shape.points()[v as usize].coords))
            })
            .collect();
        let pts = shape.points();
        let center =
            Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64);
        let radius = pts.iter().map(|p| (p - center).norm()).fold(0.0, f64::max);
        let inner = planes
            .iter()
            .map(|(n, d)| d - n.dot(&center.coords))
            .fold(f64::INFINITY, f64::min)
            .max(0.0);
        Ok(ConvexHull {
            link,
            shape,
            planes,
            center,
            radius,
            inner,
        })
    }

    /// The eight corners of a box of `half_extents` placed at `pose` (link ← box).
    pub fn from_box(
        link: usize,
        half_extents: Vector3<f64>,
        pose: &Isometry3<f64>,
    ) -> Result<ConvexHull, HullError> {
        let mut corners = [Point3::origin(); 8];
        for (k, c) in corners.iter_mut().enumerate() {
            let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            *c = pose
                * Point3::new(
                    s(1) * half_extents.x,
                    s(2) * half_extents.y,
                    s(4) * half_extents.z,
                );
        }
        ConvexHull::from_points(link, &corners)
    }

    /// The hull as a parry3d shape (link frame), for ray casts and contact.
    pub fn shape(&self) -> &ConvexPolyhedron {
        &self.shape
    }

    /// Bounding sphere, link frame: centre and radius.
    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        (self.center, self.radius)
    }

    /// Number of faces (coplanar triangles merged).
    pub fn faces(&self) -> usize {
        self.planes.len()
    }

    /// The face planes, link frame: outward unit normal `n` and offset `d`
    /// (inside ⇔ `n·p ≤ d` for every face).
    pub fn planes(&self) -> &[(Vector3<f64>, f64)] {
        &self.planes
    }

    /// A ball inside the hull: centre (that of [`bounding_sphere`](Self::bounding_sphere)) and radius.
    pub fn inner_ball(&self) -> (Point3<f64>, f64) {
        (self.center, self.inner)
    }

    /// Whether `p` (link frame) lies in the hull grown by `margin`: inside
    /// every face plane moved outward by `margin`. That contains every point
    /// within `margin` of the hull (the exact Minkowski sum) and a little more
    /// past edges and vertices: `margin·(1/cos(θ/2) − 1)` farther at an edge
    /// whose faces turn by θ (8 % of the margin at 45°; Franka's meshes turn
    /// by far less between neighbours), more at a sharp vertex (a cube's
    /// corner: `(√3 − 1)·margin`).
    /// A self filter may err towards the robot; it costs no GJK per point,
    /// which kept the paper's ring above 100 µs per frame.
    pub fn within_local(&self, p: &Point3<f64>, margin: f64) -> bool {
        if (p - self.center).norm_squared() <= self.inner * self.inner {
            return true;
        }
        self.planes
            .iter()
            .all(|(n, d)| n.dot(&p.coords) - d <= margin)
    }
}

/// Largest distance of a point from the plane through three far-apart points.
fn flatness(points: &[Point3<f64>]) -> f64 {
    let a = points[0];
    let far = |from: &dyn Fn(&Point3<f64>) -> f64| {
        points
            .iter()
            .copied()
            .max_by(|p, q| from(p).total_cmp(&from(q)))
            .unwrap_or(a)
    };
    let b = far(&|p| (p - a).norm_squared());
    let ab = b - a;
    let c = far(&|p| (p - a).cross(&ab).norm_squared());
    let n = ab.cross(&(c - a));
    let len = n.norm();
    if len == 0.0 {
        return 0.0;
    }
    let n = n / len;
    points
        .iter()
        .map(|p| (p - a).dot(&n).abs())
        .fold(0.0, f64::max)
}

/// All collision pieces of a robot, link frames.
#[derive(Clone, Debug, Default)]
pub struct Body {
    /// Capsules (URDF spheres, cylinders, capsules).
    pub capsules: Vec<Capsule>,
    /// Convex pieces (URDF meshes and boxes).
    pub hulls: Vec<ConvexHull>,
}

impl Body {
    /// A body of capsules only.
    pub fn from_capsules(capsules: Vec<Capsule>) -> Body {
        Body {
            capsules,
            hulls: Vec::new(),
        }
    }

    /// One more than the highest link index a piece is on (0 if none): the
    /// length `link_frames` must have.
    pub fn links_needed(&self) -> usize {
        let caps = self.capsules.iter().map(|c| c.link + 1);
        let hulls = self.hulls.iter().map(|h| h.link + 1);
        caps.chain(hulls).max().unwrap_or(0)
    }

    /// Whether `p` (base frame) lies within `margin` of some piece, with
    /// `link_frames[l]` = base ← link `l`. Allocation-free.
    ///
    /// # Panics
    /// If `link_frames` is shorter than [`links_needed`](Self::links_needed).
    pub fn within(&self, link_frames: &[Isometry3<f64>], p: &Point3<f64>, margin: f64) -> bool {
        self.capsules.iter().any(|c| {
            let r = c.radius + margin;
            let (a, b) = c.segment_in(&link_frames[c.link]);
            segment_distance_squared(p, &a, &b) <= r * r
        }) || self.hulls.iter().any(|h| {
            let f = &link_frames[h.link];
            // The bounding sphere in the base frame first: one transform of
            // its centre instead of the point's inverse.
            let r = h.radius + margin;
            (f * h.center - p).norm_squared() <= r * r
                && h.within_local(&f.inverse_transform_point(p), margin)
        })
    }

    /// Distance from `p` (base frame) to the nearest piece, 0 inside one.
    pub fn distance(&self, link_frames: &[Isometry3<f64>], p: &Point3<f64>) -> f64 {
        let caps = self.capsules.iter().map(|c| {
            let (a, b) = c.segment_in(&link_frames[c.link]);
            (segment_distance_squared(p, &a, &b).sqrt() - c.radius).max(0.0)
        });
        let hulls = self
            .hulls
            .iter()
            .map(|h| h.shape.distance_to_point(&link_frames[h.link], p, true));
        caps.chain(hulls).fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_a_segment_and_to_a_point() {
        let (a, b) = (Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 0.0, 2.0));
        assert_eq!(
            segment_distance_squared(&Point3::new(3.0, 0.0, 1.0), &a, &b),
            9.0
        );
        assert_eq!(
            segment_distance_squared(&Point3::new(0.0, 4.0, 5.0), &a, &b),
            25.0
        );
        assert_eq!(
            segment_distance_squared(&Point3::new(1.0, 0.0, 0.0), &a, &a),
            1.0
        );
    }

    #[test]
    fn segment_follows_the_link_frame() {
        let c = Capsule {
            link: 1,
            a: Vector3::new(0.0, 0.0, 0.1),
            b: Vector3::new(0.0, 0.0, 0.2),
            radius: 0.05,
        };
        let f = Isometry3::translation(1.0, 0.0, 0.0);
        let (a, b) = c.segment_in(&f);
        assert_eq!((a.x, a.z, b.z), (1.0, 0.1, 0.2));
    }

    /// A random cloud's hull, some points of it and around it.
    fn cloud(seed: u64) -> Vec<Point3<f64>> {
        // A small LCG: the test needs varied shapes, not statistics.
        let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut next = move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..40)
            .map(|_| Point3::new(0.2 * next(), 0.1 * next(), 0.3 * next()))
            .collect()
    }

    #[test]
    fn within_holds_every_point_near_the_hull_and_a_box_no_more_than_its_corners_allow() {
        use parry3d_f64::query::PointQuery;
        let pose = Isometry3::new(Vector3::new(0.1, 0.0, -0.2), Vector3::new(0.3, 0.5, -0.1));
        let a_box = ConvexHull::from_box(0, Vector3::new(0.1, 0.05, 0.2), &pose).unwrap();
        for seed in 0..20 {
            let hull = ConvexHull::from_points(0, &cloud(seed)).unwrap();
            for (k, q) in cloud(seed + 1000).iter().enumerate() {
                let q = Point3::from(q.coords * 1.6);
                for margin in [0.0, 0.005, 0.02, 0.05] {
                    let d = hull.shape().distance_to_local_point(&q, true);
                    if d <= margin - 1e-12 {
                        assert!(hull.within_local(&q, margin), "seed {seed} point {k}: {d}");
                    }
                    // A box's faces meet at 90°: the grown box reaches at most
                    // √2·margin from it (at its edges), √3·margin at corners.
                    let d = a_box.shape().distance_to_local_point(&q, true);
                    if d <= margin - 1e-12 {
                        assert!(a_box.within_local(&q, margin), "box, point {k}: {d}");
                    }
                    if d > 3f64.sqrt() * margin + 1e-12 {
                        assert!(!a_box.within_local(&q, margin), "box, point {k}: {d}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_box_hull_is_the_box() {
        use parry3d_f64::query::PointQuery;
        use parry3d_f64::shape::Cuboid;
        let half = Vector3::new(0.1, 0.2, 0.05);
        let pose = Isometry3::new(Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.4, -0.2, 0.9));
        let hull = ConvexHull::from_box(2, half, &pose).unwrap();
        assert_eq!(hull.faces(), 6);
        let cuboid = Cuboid::new(half);
        for q in cloud(7) {
            let q = pose * Point3::from(q.coords * 3.0);
            let want = cuboid.distance_to_point(&pose, &q, true);
            let got = hull.shape().distance_to_local_point(&q, true);
            assert!((want - got).abs() < 1e-9, "{want} vs {got}");
        }
    }

    #[test]
    fn body_tests_points_in_link_frames() {
        let hull = ConvexHull::from_box(1, Vector3::new(0.05, 0.05, 0.05), &Isometry3::identity())
            .unwrap();
        let body = Body {
            capsules: vec![Capsule {
                link: 0,
                a: Vector3::zeros(),
                b: Vector3::new(0.0, 0.0, 0.1),
                radius: 0.02,
            }],
            hulls: vec![hull],
        };
        assert_eq!(body.links_needed(), 2);
        let frames = [Isometry3::identity(), Isometry3::translation(1.0, 0.0, 0.0)];
        // On the moved box (link 1), not on the capsule at the origin.
        assert!(body.within(&frames, &Point3::new(1.06, 0.0, 0.0), 0.02));
        assert!(!body.within(&frames, &Point3::new(1.08, 0.0, 0.0), 0.02));
        assert!(body.within(&frames, &Point3::new(0.03, 0.0, 0.05), 0.02));
        assert!(!body.within(&frames, &Point3::new(0.06, 0.0, 0.05), 0.02));
        assert!((body.distance(&frames, &Point3::new(1.08, 0.0, 0.0)) - 0.03).abs() < 1e-12);
        assert!((body.distance(&frames, &Point3::new(0.06, 0.0, 0.05)) - 0.04).abs() < 1e-12);
    }

    #[test]
    fn degenerate_points_are_refused_not_panicked_on() {
        let flat: Vec<_> = (0..10)
            .map(|k| Point3::new(k as f64, (k * k) as f64, 0.0))
            .collect();
        assert!(matches!(
            ConvexHull::from_points(0, &flat),
            Err(HullError::Flat(_))
        ));
        let line: Vec<_> = (0..10).map(|k| Point3::new(k as f64, 0.0, 0.0)).collect();
        assert!(matches!(
            ConvexHull::from_points(0, &line),
            Err(HullError::Flat(_))
        ));
        let same = vec![Point3::new(1.0, 2.0, 3.0); 8];
        assert!(matches!(
            ConvexHull::from_points(0, &same),
            Err(HullError::Flat(_))
        ));
        assert_eq!(
            ConvexHull::from_points(0, &flat[..3]).unwrap_err(),
            HullError::TooFewPoints(3)
        );
        let mut nan = cloud(1);
        nan[5].y = f64::NAN;
        assert_eq!(
            ConvexHull::from_points(0, &nan).unwrap_err(),
            HullError::NotFinite(5)
        );
    }
}
