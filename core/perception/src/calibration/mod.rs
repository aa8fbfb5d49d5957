//! Skin and ToF calibration files: parsing, validation, `file:line:column` errors.
//!
//! The formats are documented in the [crate docs](crate). Loaders resolve
//! link names through a caller closure so they work with any robot model.
//! [`skin_file`] reads skin files, [`tof_file`] ToF ring files.

use std::path::Path;

use serde::Deserialize;

mod skin_file;
mod tof_file;

pub use skin_file::{SkinCalibration, SkinPatch, Taxel};
pub use tof_file::{
    DEFAULT_FOV_DEG, DEFAULT_MAX_RANGE, DEFAULT_RATE_HZ, DEFAULT_ZONES, MAX_ZONES, TofCalibration,
    TofSensor, rotation_from_rpy,
};

pub use priostack_location::Location;

/// The location of byte `byte` of `text` (the content of `path`), or the
/// whole file without a byte.
fn at(path: &Path, text: &str, byte: Option<usize>) -> Location {
    match byte {
        Some(b) => Location::at(path, text, b),
        None => Location::file(path),
    }
}

/// Errors of [`CalibrationFile::load`] and [`CalibrationFile::from_str`].
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("{path}: cannot read calibration file: {source}")]
    Read {
        /// The path.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key, missing key or wrong type.
    #[error("{at}: {message}")]
    Parse {
        /// Where.
        at: Location,
        /// The parser's message.
        message: String,
    },
    /// A patch or sensor names a link the robot does not have.
    #[error("{at}: {owner}: unknown link '{link}'")]
    UnknownLink {
        /// Where the link name is written.
        at: Location,
        /// "patch 'forearm'" or "sensor 'elbow_0'".
        owner: String,
        /// The link name.
        link: String,
    },
    /// A taxel entry is invalid (id order, neighbours, normal, position).
    #[error("{at}: taxel {id}: {message}")]
    Taxel {
        /// Where.
        at: Location,
        /// The taxel id concerned.
        id: usize,
        /// What is wrong.
        message: String,
    },
    /// A ToF sensor entry is invalid.
    #[error("{at}: sensor '{sensor}': {message}")]
    Sensor {
        /// Where.
        at: Location,
        /// Sensor name.
        sensor: String,
        /// What is wrong.
        message: String,
    },
    /// Any other invalid value.
    #[error("{at}: {message}")]
    Invalid {
        /// Where.
        at: Location,
        /// What is wrong.
        message: String,
    },
}

/// What a calibration check returns.
pub type Result<T> = std::result::Result<T, CalibrationError>;

/// Relative tolerance on the length of a calibration normal.
pub const NORMAL_TOLERANCE: f64 = 1e-3;

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| CalibrationError::Read {
        path: path.display().to_string(),
        source,
    })
}

fn parse<T: for<'de> Deserialize<'de>>(text: &str, path: &Path) -> Result<T> {
    toml::from_str(text).map_err(|e| CalibrationError::Parse {
        at: at(path, text, e.span().map(|s| s.start)),
        message: e.message().trim().to_string(),
    })
}

/// Resolves a link name of the robot the calibration is for to its index.
pub type LinkIndex<'a> = dyn Fn(&str) -> Option<usize> + 'a;

/// Positions in the text being validated.
pub struct Spans<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Spans<'_> {
    /// Where byte range `span` starts.
    pub fn at(&self, span: std::ops::Range<usize>) -> Location {
        Location::at(self.path, self.text, span.start)
    }

    /// The whole file (a problem without a position).
    pub fn file(&self) -> Location {
        Location::file(self.path)
    }
}

/// A calibration file format (the skin, the ToF ring): the schema serde
/// reads (`Raw`), then the checks serde cannot express, every error naming
/// `file:line:column`. Link names resolve through the caller's
/// [`LinkIndex`], so any robot model works.
pub trait CalibrationFile: Sized {
    /// The file's schema.
    type Raw: for<'de> Deserialize<'de>;

    /// Validate a parsed file against the robot's links.
    fn validate(raw: Self::Raw, spans: &Spans<'_>, link_index: &LinkIndex<'_>) -> Result<Self>;

    /// Parse and validate calibration text; `path` is used in messages only.
    fn from_str(text: &str, path: &Path, link_index: &LinkIndex<'_>) -> Result<Self> {
        Self::validate(parse(text, path)?, &Spans { path, text }, link_index)
    }

    /// Read and validate a calibration file.
    fn load(path: &Path, link_index: &LinkIndex<'_>) -> Result<Self> {
        Self::from_str(&read(path)?, path, link_index)
    }
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests;
