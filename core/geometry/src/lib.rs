//! The collision geometry of a robot's links, in link frames: what the robot
//! model reads from a URDF, what perception's ToF self filter tests points
//! against, and what the simulator casts rays at. It sits below all three so
//! that none of them depends on another for it.

#![deny(missing_docs)]

use nalgebra::{Isometry3, Point3, Vector3};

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
}
