//! Serial-chain robot model from a URDF (being written).

use nalgebra::Vector3;

/// A collision capsule rigidly attached to a link: the segment `a`–`b` (link
/// frame, metres) swept by a sphere of `radius`.
#[derive(Clone, Debug, PartialEq)]
pub struct Capsule {
    /// Link index (as in `RobotModel::link_names`).
    pub link: usize,
    /// First sphere centre, link frame.
    pub a: Vector3<f64>,
    /// Second sphere centre, link frame.
    pub b: Vector3<f64>,
    /// Radius, metres.
    pub radius: f64,
}
