//! Perception: raw sensor frames → the contacts and obstacles the tasks see.
//!
//! - [`calibration`]: the skin and ToF calibration files (shared by the
//!   simulator and real robots) and their loaders, with `file:line:column`
//!   errors.
//! - [`skin`]: tactile frame → [`PsContact`]s (paper Section II-A, Fig. 2).
//! - [`tof`]: ToF zone frame → [`PsObstacle`]s (paper Section II-B, eq. 1),
//!   plus the zone geometry ([`zone_point`], [`zone_direction`]) the simulator
//!   must use too.
//! - [`dbscan`]: grid-accelerated DBSCAN (paper ref. \[26\]).
//!
//! Link frames come in as `&[Isometry3<f64>]` (base ← link, indexed by link
//! index) and link names are resolved at load time by a caller closure, so this
//! module does not depend on the robot model.
//!
//! # Skin calibration file (`configs/skins/*.toml`)
//!
//! ```toml
//! [skin]
//! name = "panda_skin"
//! baseline = 10000          # raw counts at rest (u16)
//! min_raw = 1000            # effective range (u16); readings are clamped into it
//! max_raw = 35000
//! pitch = 0.0075            # m, informative, optional
//! taxel_diameter = 0.0035   # m, informative, optional
//!
//! [[patch]]                 # the taxels on one link
//! name = "forearm"
//! link = "panda_link5"
//! taxels = [
//!   # position and outward unit normal in the LINK frame; neighbours = global ids
//!   { id = 0, position = [0.0, 0.065, -0.2], normal = [0.0, 1.0, 0.0], neighbours = [1, 54] },
//! ]
//! ```
//!
//! Rules: taxel ids are global, contiguous and in file order starting at 0
//! (the k-th taxel of the file has id k, and a tactile frame carries one raw
//! value per taxel in id order); `neighbours` (optional, default empty) must be
//! in range, not the taxel itself, without duplicates and symmetric (a lists b
//! ⇒ b lists a). Neighbours on another link are allowed but never merge
//! contacts. Normals must have length 1 within 1e-3 and are renormalised.
//! Unknown keys and unknown links are errors.
//!
//! # ToF calibration file (`configs/sensors/*.toml`)
//!
//! ```toml
//! [defaults]           # optional; each key optional (VL53L5CX values shown)
//! zones = 8            # zones per side (8×8)
//! fov_deg = 45.0       # square field of view, degrees
//! max_range = 4.0      # m; readings beyond are invalid
//! rate_hz = 15.0
//!
//! [[tof]]
//! name = "elbow_0"
//! link = "panda_link3"
//! position = [0.075, 0.0, -0.05]   # sensor origin in the link frame, m
//! rpy = [0.0, 1.5708, 0.0]         # sensor frame in link frame, URDF convention
//!                                  # R = Rz(yaw)·Ry(pitch)·Rx(roll); sensor z = viewing direction
//! # zones / fov_deg / max_range / rate_hz may be overridden per sensor
//! ```
//!
//! Zone geometry: distances are perpendicular to the sensor face; for zone
//! (i, j), i = row, j = column, `θ_k = (k − (zones−1)/2)·(fov/zones)` and the
//! point is `(d·tan θ_i, d·tan θ_j, d)` in the sensor frame. The zone index
//! within one sensor's frame is `i·zones + j`.
//!
//! # Raw frames
//!
//! [`TactileFrameRef`]: one `u16` per taxel, global id order.
//! [`TofFrameRef`]: `distance_mm` and `status`, each `Σ_s zones_s²` entries,
//! sensor-major in calibration order (with no per-sensor `zones` override that
//! is `n_sensors · zones²`). Status [`TOF_STATUS_VALID`] (5) and
//! [`TOF_STATUS_VALID_LARGE_PULSE`] (9) are valid, every other value is not.
//!
//! # Output buffers
//!
//! The extractors write into a caller-owned `Vec` that they `clear()` and push
//! into, and they never grow it: `process` refuses (with
//! [`PerceptionError::OutputCapacity`]) a `Vec` whose capacity is below the
//! extractor's `max_contacts()` / `max_obstacles()` bound, so a `Vec` made by
//! `new_output()` (or with that capacity reserved) is never reallocated.
//!
//! [`PsContact`]: priostack_abi::PsContact
//! [`PsObstacle`]: priostack_abi::PsObstacle

pub mod calibration;
pub mod dbscan;
pub mod skin;
pub mod tof;

#[cfg(test)]
mod no_alloc_tests;
#[cfg(test)]
mod test_support;

pub use calibration::{
    CalibrationError, CalibrationFile, LinkIndex, Location, SkinCalibration, SkinPatch, Taxel,
    TofCalibration, TofSensor,
};
pub use dbscan::Dbscan;
pub use skin::{ContactExtractor, SkinParams};
pub use tof::{ObstacleExtractor, TofParams, ZoneFate, zone_direction, zone_point};

/// VL53L5CX target status: range valid.
pub const TOF_STATUS_VALID: u8 = 5;
/// VL53L5CX target status: range valid with a large pulse (possibly merged targets).
pub const TOF_STATUS_VALID_LARGE_PULSE: u8 = 9;
/// Status the simulator writes for a zone that saw nothing.
pub const TOF_STATUS_NO_TARGET: u8 = 255;

/// Whether a VL53L5CX zone status denotes a usable distance.
#[inline]
pub fn tof_status_is_valid(status: u8) -> bool {
    status == TOF_STATUS_VALID || status == TOF_STATUS_VALID_LARGE_PULSE
}

/// One tactile frame: one raw value per taxel, in global id order.
#[derive(Clone, Copy, Debug)]
pub struct TactileFrameRef<'a> {
    /// Raw 16-bit readings.
    pub raw: &'a [u16],
}

/// One ToF frame of all sensors of a calibration, sensor-major, calibration
/// order, each sensor's zones in `i·zones + j` order.
#[derive(Clone, Copy, Debug)]
pub struct TofFrameRef<'a> {
    /// Perpendicular distance per zone, millimetres.
    pub distance_mm: &'a [u16],
    /// VL53L5CX target status per zone (see [`tof_status_is_valid`]).
    pub status: &'a [u8],
}

/// Errors of [`ContactExtractor::process`] and [`ObstacleExtractor::process`].
/// No strings: these can happen on the hot path.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PerceptionError {
    /// The frame does not match the calibration.
    #[error("{what} has {got} entries, the calibration expects {expected}")]
    FrameLength {
        /// Which array ("tactile frame", "ToF distance_mm", "ToF status").
        what: &'static str,
        /// Entries the calibration expects.
        expected: usize,
        /// Entries received.
        got: usize,
    },
    /// A calibration or capsule names a link that has no frame.
    #[error("{what} is on link {link}, but only {frames} link frames were given")]
    MissingLinkFrame {
        /// What needed the frame ("taxel", "ToF sensor", "capsule").
        what: &'static str,
        /// The link index.
        link: usize,
        /// Number of frames given.
        frames: usize,
    },
    /// The output `Vec` could grow: its capacity is below the bound.
    #[error("output buffer capacity {capacity} is below the required {needed}")]
    OutputCapacity {
        /// Capacity of the caller's `Vec`.
        capacity: usize,
        /// Capacity needed (`max_contacts()` / `max_obstacles()`).
        needed: usize,
    },
    /// A processing parameter is out of its domain.
    #[error("parameter {name} = {value} is invalid: {rule}")]
    InvalidParam {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        rule: &'static str,
    },
}
