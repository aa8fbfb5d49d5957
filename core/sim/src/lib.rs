//! priostack's built-in simulator: a deterministic, seeded arm
//! among compliant boxes, with a tactile skin and an elbow ring of ToF sensors
//! (docs/ARCHITECTURE.md, "The simulator"). The arm is the stack's robot (any serial chain of a URDF: the
//! Panda of the paper, the UR5 of `configs/robots/ur5.urdf`, ...); skin and ToF
//! are simulated only when the stack declares them.
//!
//! - [`scene`]: the scene file (boxes, waypoints, start poses).
//! - [`layout`]: generators of the committed skin and ToF ring description files.
//! - [`sim`]: the [`Simulator`] itself, stepped in lockstep by the caller.
//!
//! Sensor models: a taxel inside a box at depth δ feels `k·δ·(1 + δ/δ_s)` newtons
//! (`k` the box's stiffness, `δ_s` [`SimConfig::skin_stiffening`]); a share of it
//! spreads to its neighbours; raw = baseline +
//! sensitivity·force + Gaussian noise, clamped to the calibration's range. A
//! ToF zone casts `n×n` sub-rays against the boxes and the robot's own capsules
//! and reports the nearest perpendicular distance plus Gaussian noise.
//! Randomness comes from ChaCha8 streams seeded by [`SimConfig::seed`]: the
//! same seed gives bit-identical frames. Contacts push the arm back through a
//! joint admittance (a contact torque `τ` adds `τ / b` to the commanded joint
//! velocity, `b` = [`SimConfig::joint_damping`]; infinite: a kinematic arm that
//! obstacles never push, only deform).

pub mod layout;
pub mod scene;
pub mod sim;

pub use scene::{Scene, SceneBox, SceneError, StartPose, WaypointMismatch};
pub use sim::{
    GroundTruth, SKIN_COUNTS_PER_NEWTON, SensorSample, SimConfig, SimError, Simulator,
    TOF_STATUS_DROPPED, TofSample,
};
pub mod experiment;
pub mod lockstep;
pub mod plant;

pub use plant::SimPlant;
