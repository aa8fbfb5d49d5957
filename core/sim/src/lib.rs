//! priostack's built-in simulator: a kinematic, deterministic, seeded Panda
//! among compliant boxes, with a tactile skin and an elbow ring of ToF sensors.

pub mod layout;
pub mod scene;
