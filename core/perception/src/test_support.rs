//! What the crate's unit tests share: the calibration fixtures of
//! `tests/fixtures/calibration` and the link names they use.

use crate::{CalibrationFile, SkinCalibration, TofCalibration};
use std::path::PathBuf;

/// The fixtures' links: link3 carries the ToF sensors, link5 and the hand
/// the skin patches.
pub fn links(name: &str) -> Option<usize> {
    match name {
        "panda_link3" => Some(3),
        "panda_link5" => Some(5),
        "panda_hand" => Some(8),
        _ => None,
    }
}

/// Path of fixture `name`.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/calibration")
        .join(name)
}

/// `valid-skin.toml`: 13 taxels on link5 and the hand.
pub fn skin() -> SkinCalibration {
    SkinCalibration::load(&fixture("valid-skin.toml"), &links).unwrap()
}

/// `valid-tof.toml`: two sensors on link3.
pub fn tof() -> TofCalibration {
    TofCalibration::load(&fixture("valid-tof.toml"), &links).unwrap()
}
