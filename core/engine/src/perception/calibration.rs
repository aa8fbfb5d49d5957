//! Skin and ToF calibration files: parsing, validation, `file:line:column` errors.
//!
//! The formats are documented in the [parent module](super). Loaders resolve
//! link names through a caller closure so they work with any robot model.

use std::fmt;
use std::ops::Range;
use std::path::Path;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use toml::Spanned;

/// Where in which file something is. `line`/`column` are 1-based; `None`
/// when the problem has no position (for example an I/O error).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Location {
    /// File path as given to the loader.
    pub path: String,
    /// Line and column (1-based, column in characters).
    pub line_column: Option<(usize, usize)>,
}

impl Location {
    fn at(path: &Path, text: &str, byte: Option<usize>) -> Self {
        Self {
            path: path.display().to_string(),
            line_column: byte.map(|b| line_column(text, b)),
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line_column {
            Some((l, c)) => write!(f, "{}:{l}:{c}", self.path),
            None => write!(f, "{}", self.path),
        }
    }
}

/// Converts a byte offset into 1-based (line, column in characters).
fn line_column(text: &str, byte: usize) -> (usize, usize) {
    let byte = byte.min(text.len());
    // Spans from the parser are on char boundaries; be safe anyway.
    let mut b = byte;
    while !text.is_char_boundary(b) {
        b -= 1;
    }
    let before = &text[..b];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// Errors of [`SkinCalibration::load`] / [`TofCalibration::load`] and their
/// `from_str` counterparts.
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

/// Relative tolerance on the length of a calibration normal.
pub const NORMAL_TOLERANCE: f64 = 1e-3;

fn read(path: &Path) -> Result<String, CalibrationError> {
    std::fs::read_to_string(path).map_err(|source| CalibrationError::Read {
        path: path.display().to_string(),
        source,
    })
}

fn parse<T: for<'de> Deserialize<'de>>(text: &str, path: &Path) -> Result<T, CalibrationError> {
    toml::from_str(text).map_err(|e| CalibrationError::Parse {
        at: Location::at(path, text, e.span().map(|s| s.start)),
        message: e.message().trim().to_string(),
    })
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

// ---------------------------------------------------------------------------
// Skin
// ---------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSkinFile {
    skin: RawSkinHeader,
    #[serde(default)]
    patch: Vec<RawPatch>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSkinHeader {
    name: String,
    baseline: Spanned<u16>,
    min_raw: Spanned<u16>,
    max_raw: Spanned<u16>,
    pitch: Option<Spanned<f64>>,
    taxel_diameter: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPatch {
    name: Spanned<String>,
    link: Spanned<String>,
    #[serde(default)]
    taxels: Vec<Spanned<RawTaxel>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTaxel {
    id: Spanned<usize>,
    position: Spanned<[f64; 3]>,
    normal: Spanned<[f64; 3]>,
    neighbours: Option<Spanned<Vec<usize>>>,
}

/// A patch: the taxels of one link.
#[derive(Clone, Debug, PartialEq)]
pub struct SkinPatch {
    /// Patch name.
    pub name: String,
    /// Link name as written in the file.
    pub link_name: String,
    /// Link index (from the loader's closure).
    pub link: usize,
    /// Global ids of its taxels.
    pub taxels: Range<usize>,
}

/// One taxel.
#[derive(Clone, Debug, PartialEq)]
pub struct Taxel {
    /// Link index.
    pub link: usize,
    /// Index of its patch in [`SkinCalibration::patches`].
    pub patch: usize,
    /// Centre, link frame, metres.
    pub position: Vector3<f64>,
    /// Outward unit normal, link frame.
    pub normal: Vector3<f64>,
}

/// A validated skin calibration (see the [module docs](super) for the file).
#[derive(Clone, Debug)]
pub struct SkinCalibration {
    name: String,
    baseline: u16,
    min_raw: u16,
    max_raw: u16,
    pitch: Option<f64>,
    taxel_diameter: Option<f64>,
    patches: Vec<SkinPatch>,
    taxels: Vec<Taxel>,
    // Neighbours in CSR form, each list sorted: neighbours of k are
    // `neighbour_ids[neighbour_start[k]..neighbour_start[k + 1]]`.
    neighbour_start: Vec<usize>,
    neighbour_ids: Vec<u32>,
}

impl SkinCalibration {
    /// Reads and validates a skin calibration file.
    pub fn load(
        path: &Path,
        link_index: &dyn Fn(&str) -> Option<usize>,
    ) -> Result<Self, CalibrationError> {
        let text = read(path)?;
        Self::from_str(&text, path, link_index)
    }

    /// Parses and validates calibration text; `path` is used in messages only.
    pub fn from_str(
        text: &str,
        path: &Path,
        link_index: &dyn Fn(&str) -> Option<usize>,
    ) -> Result<Self, CalibrationError> {
        let raw: RawSkinFile = parse(text, path)?;
        let at = |span: Range<usize>| Location::at(path, text, Some(span.start));
        let h = &raw.skin;

        if h.min_raw.get_ref() >= h.max_raw.get_ref() {
            return Err(CalibrationError::Invalid {
                at: at(h.max_raw.span()),
                message: format!(
                    "max_raw ({}) must be greater than min_raw ({})",
                    h.max_raw.get_ref(),
                    h.min_raw.get_ref()
                ),
            });
        }
        if !(h.min_raw.get_ref()..=h.max_raw.get_ref()).contains(&h.baseline.get_ref()) {
            return Err(CalibrationError::Invalid {
                at: at(h.baseline.span()),
                message: format!(
                    "baseline ({}) must lie in [min_raw, max_raw] = [{}, {}]",
                    h.baseline.get_ref(),
                    h.min_raw.get_ref(),
                    h.max_raw.get_ref()
                ),
            });
        }
        for (key, v) in [("pitch", &h.pitch), ("taxel_diameter", &h.taxel_diameter)] {
            if let Some(v) = v
                && !(v.get_ref().is_finite() && *v.get_ref() > 0.0)
            {
                return Err(CalibrationError::Invalid {
                    at: at(v.span()),
                    message: format!("{key} must be a positive length in metres"),
                });
            }
        }

        let n: usize = raw.patch.iter().map(|p| p.taxels.len()).sum();
        let mut patches = Vec::with_capacity(raw.patch.len());
        let mut taxels = Vec::with_capacity(n);
        let mut neighbour_start = Vec::with_capacity(n + 1);
        let mut neighbour_ids = Vec::new();
        // Span of each taxel's neighbour list, for the symmetry check's message.
        let mut neighbour_span = Vec::with_capacity(n);
        neighbour_start.push(0);

        for (pi, p) in raw.patch.iter().enumerate() {
            if let Some(prev) = patches
                .iter()
                .find(|q: &&SkinPatch| q.name == *p.name.get_ref())
            {
                return Err(CalibrationError::Invalid {
                    at: at(p.name.span()),
                    message: format!("duplicate patch name '{}'", prev.name),
                });
            }
            let link =
                link_index(p.link.get_ref()).ok_or_else(|| CalibrationError::UnknownLink {
                    at: at(p.link.span()),
                    owner: format!("patch '{}'", p.name.get_ref()),
                    link: p.link.get_ref().clone(),
                })?;
            let first = taxels.len();
            for t in &p.taxels {
                let t_span = t.span();
                let t = t.get_ref();
                let id = *t.id.get_ref();
                let expected = taxels.len();
                let taxel_err = |span: Range<usize>, message: String| CalibrationError::Taxel {
                    at: at(span),
                    id,
                    message,
                };
                if id != expected {
                    return Err(taxel_err(
                        t.id.span(),
                        format!(
                            "expected id {expected}: ids are global, contiguous and in file order from 0"
                        ),
                    ));
                }
                if !finite3(t.position.get_ref()) {
                    return Err(taxel_err(
                        t.position.span(),
                        "position is not finite".into(),
                    ));
                }
                let normal = Vector3::from(*t.normal.get_ref());
                let len = normal.norm();
                // Also rejects NaN lengths.
                if (len - 1.0).abs().is_nan() || (len - 1.0).abs() > NORMAL_TOLERANCE {
                    return Err(taxel_err(
                        t.normal.span(),
                        format!(
                            "normal has length {len}; expected a unit vector (within {NORMAL_TOLERANCE})"
                        ),
                    ));
                }
                let mut list: Vec<u32> = Vec::new();
                let span = match &t.neighbours {
                    Some(nb) => {
                        for &b in nb.get_ref() {
                            if b >= n {
                                return Err(taxel_err(
                                    nb.span(),
                                    format!("neighbour {b} out of range (the file has {n} taxels)"),
                                ));
                            }
                            if b == id {
                                return Err(taxel_err(
                                    nb.span(),
                                    "lists itself as a neighbour".into(),
                                ));
                            }
                            list.push(b as u32);
                        }
                        nb.span()
                    }
                    None => t_span.clone(),
                };
                list.sort_unstable();
                if let Some(w) = list.windows(2).find(|w| w[0] == w[1]) {
                    return Err(taxel_err(span, format!("neighbour {} listed twice", w[0])));
                }
                neighbour_ids.extend_from_slice(&list);
                neighbour_start.push(neighbour_ids.len());
                neighbour_span.push(span);
                taxels.push(Taxel {
                    link,
                    patch: pi,
                    position: Vector3::from(*t.position.get_ref()),
                    normal: normal / len,
                });
            }
            patches.push(SkinPatch {
                name: p.name.get_ref().clone(),
                link_name: p.link.get_ref().clone(),
                link,
                taxels: first..taxels.len(),
            });
        }

        let calib = Self {
            name: h.name.clone(),
            baseline: *h.baseline.get_ref(),
            min_raw: *h.min_raw.get_ref(),
            max_raw: *h.max_raw.get_ref(),
            pitch: h.pitch.as_ref().map(|v| *v.get_ref()),
            taxel_diameter: h.taxel_diameter.as_ref().map(|v| *v.get_ref()),
            patches,
            taxels,
            neighbour_start,
            neighbour_ids,
        };
        for (a, span) in neighbour_span.iter().enumerate() {
            for &b in calib.neighbours(a) {
                if calib
                    .neighbours(b as usize)
                    .binary_search(&(a as u32))
                    .is_err()
                {
                    return Err(CalibrationError::Taxel {
                        at: at(span.clone()),
                        id: a,
                        message: format!(
                            "lists neighbour {b}, but taxel {b} does not list {a} (neighbours must be symmetric)"
                        ),
                    });
                }
            }
        }
        Ok(calib)
    }

    /// Skin name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Raw counts at rest.
    pub fn baseline(&self) -> u16 {
        self.baseline
    }
    /// Lower end of the effective range.
    pub fn min_raw(&self) -> u16 {
        self.min_raw
    }
    /// Upper end of the effective range.
    pub fn max_raw(&self) -> u16 {
        self.max_raw
    }
    /// Taxel pitch, metres (informative).
    pub fn pitch(&self) -> Option<f64> {
        self.pitch
    }
    /// Taxel diameter, metres (informative).
    pub fn taxel_diameter(&self) -> Option<f64> {
        self.taxel_diameter
    }
    /// Patches in file order.
    pub fn patches(&self) -> &[SkinPatch] {
        &self.patches
    }
    /// Taxels in id order.
    pub fn taxels(&self) -> &[Taxel] {
        &self.taxels
    }
    /// Number of taxels (= length of a tactile frame).
    pub fn len(&self) -> usize {
        self.taxels.len()
    }
    /// Whether the skin has no taxel.
    pub fn is_empty(&self) -> bool {
        self.taxels.is_empty()
    }
    /// Sorted neighbour ids of taxel `id` (any link). Panics if `id >= len()`.
    pub fn neighbours(&self, id: usize) -> &[u32] {
        &self.neighbour_ids[self.neighbour_start[id]..self.neighbour_start[id + 1]]
    }
}

// ---------------------------------------------------------------------------
// ToF
// ---------------------------------------------------------------------------

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawTofSettings {
    zones: Option<Spanned<usize>>,
    fov_deg: Option<Spanned<f64>>,
    max_range: Option<Spanned<f64>>,
    rate_hz: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTofFile {
    #[serde(default)]
    defaults: RawTofSettings,
    #[serde(default)]
    tof: Vec<Spanned<RawTof>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTof {
    name: Spanned<String>,
    link: Spanned<String>,
    position: Spanned<[f64; 3]>,
    rpy: Spanned<[f64; 3]>,
    zones: Option<Spanned<usize>>,
    fov_deg: Option<Spanned<f64>>,
    max_range: Option<Spanned<f64>>,
    rate_hz: Option<Spanned<f64>>,
}

/// Default zones per side (VL53L5CX 8×8 mode).
pub const DEFAULT_ZONES: usize = 8;
/// Default square field of view, degrees (VL53L5CX).
pub const DEFAULT_FOV_DEG: f64 = 45.0;
/// Default maximum range, metres (VL53L5CX).
pub const DEFAULT_MAX_RANGE: f64 = 4.0;
/// Default frame rate, Hz (VL53L5CX 8×8 mode).
pub const DEFAULT_RATE_HZ: f64 = 15.0;
/// Largest zone grid side accepted.
pub const MAX_ZONES: usize = 64;

/// One ToF sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct TofSensor {
    /// Sensor name.
    pub name: String,
    /// Link name as written in the file.
    pub link_name: String,
    /// Link index (from the loader's closure).
    pub link: usize,
    /// Mounting pose: link ← sensor (sensor z = viewing direction).
    pub pose: Isometry3<f64>,
    /// Zones per side.
    pub zones: usize,
    /// Square field of view, degrees.
    pub fov_deg: f64,
    /// Maximum range, metres.
    pub max_range: f64,
    /// Frame rate, Hz.
    pub rate_hz: f64,
}

/// A validated ToF calibration (see the [module docs](super) for the file).
#[derive(Clone, Debug)]
pub struct TofCalibration {
    sensors: Vec<TofSensor>,
    // Start of each sensor's zones in a frame; one extra entry = total.
    zone_offset: Vec<usize>,
}

/// URDF `rpy`: R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn rotation_from_rpy(rpy: [f64; 3]) -> Rotation3<f64> {
    // nalgebra's from_euler_angles(roll, pitch, yaw) is exactly Rz·Ry·Rx.
    Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2])
}

impl TofCalibration {
    /// Reads and validates a ToF calibration file.
    pub fn load(
        path: &Path,
        link_index: &dyn Fn(&str) -> Option<usize>,
    ) -> Result<Self, CalibrationError> {
        let text = read(path)?;
        Self::from_str(&text, path, link_index)
    }

    /// Parses and validates calibration text; `path` is used in messages only.
    pub fn from_str(
        text: &str,
        path: &Path,
        link_index: &dyn Fn(&str) -> Option<usize>,
    ) -> Result<Self, CalibrationError> {
        let raw: RawTofFile = parse(text, path)?;
        let at = |span: Range<usize>| Location::at(path, text, Some(span.start));
        let d = &raw.defaults;

        if raw.tof.is_empty() {
            return Err(CalibrationError::Invalid {
                at: Location::at(path, text, None),
                message: "no [[tof]] sensor".into(),
            });
        }
        let mut sensors: Vec<TofSensor> = Vec::with_capacity(raw.tof.len());
        let mut zone_offset = Vec::with_capacity(raw.tof.len() + 1);
        zone_offset.push(0);
        for t in &raw.tof {
            let t = t.get_ref();
            let name = t.name.get_ref().clone();
            let err = |span: Range<usize>, message: String| CalibrationError::Sensor {
                at: at(span),
                sensor: name.clone(),
                message,
            };
            if sensors.iter().any(|s| s.name == name) {
                return Err(err(t.name.span(), "duplicate sensor name".into()));
            }
            let link =
                link_index(t.link.get_ref()).ok_or_else(|| CalibrationError::UnknownLink {
                    at: at(t.link.span()),
                    owner: format!("sensor '{name}'"),
                    link: t.link.get_ref().clone(),
                })?;
            if !finite3(t.position.get_ref()) {
                return Err(err(t.position.span(), "position is not finite".into()));
            }
            if !finite3(t.rpy.get_ref()) {
                return Err(err(t.rpy.span(), "rpy is not finite".into()));
            }
            // Per-sensor value, else [defaults], else the VL53L5CX value.
            let pick_usize = |own: &Option<Spanned<usize>>, def: &Option<Spanned<usize>>, dv| {
                own.as_ref()
                    .or(def.as_ref())
                    .map_or((dv, None), |v| (*v.get_ref(), Some(v.span())))
            };
            let pick_f64 = |own: &Option<Spanned<f64>>, def: &Option<Spanned<f64>>, dv| {
                own.as_ref()
                    .or(def.as_ref())
                    .map_or((dv, None), |v| (*v.get_ref(), Some(v.span())))
            };
            let whole = || t.name.span();
            let (zones, zs) = pick_usize(&t.zones, &d.zones, DEFAULT_ZONES);
            if !(1..=MAX_ZONES).contains(&zones) {
                return Err(err(
                    zs.unwrap_or_else(whole),
                    format!("zones = {zones} must be in 1..={MAX_ZONES}"),
                ));
            }
            let (fov_deg, fs) = pick_f64(&t.fov_deg, &d.fov_deg, DEFAULT_FOV_DEG);
            if !(fov_deg > 0.0 && fov_deg < 180.0) {
                return Err(err(
                    fs.unwrap_or_else(whole),
                    format!("fov_deg = {fov_deg} must be in (0, 180)"),
                ));
            }
            let (max_range, ms) = pick_f64(&t.max_range, &d.max_range, DEFAULT_MAX_RANGE);
            if !(max_range.is_finite() && max_range > 0.0) {
                return Err(err(
                    ms.unwrap_or_else(whole),
                    format!("max_range = {max_range} must be positive"),
                ));
            }
            let (rate_hz, rs) = pick_f64(&t.rate_hz, &d.rate_hz, DEFAULT_RATE_HZ);
            if !(rate_hz.is_finite() && rate_hz > 0.0) {
                return Err(err(
                    rs.unwrap_or_else(whole),
                    format!("rate_hz = {rate_hz} must be positive"),
                ));
            }
            let pose = Isometry3::from_parts(
                Translation3::from(Vector3::from(*t.position.get_ref())),
                UnitQuaternion::from_rotation_matrix(&rotation_from_rpy(*t.rpy.get_ref())),
            );
            zone_offset.push(zone_offset[sensors.len()] + zones * zones);
            sensors.push(TofSensor {
                name,
                link_name: t.link.get_ref().clone(),
                link,
                pose,
                zones,
                fov_deg,
                max_range,
                rate_hz,
            });
        }
        Ok(Self {
            sensors,
            zone_offset,
        })
    }

    /// Sensors in file order (= frame order).
    pub fn sensors(&self) -> &[TofSensor] {
        &self.sensors
    }

    /// Total zones of all sensors = length of a ToF frame.
    pub fn total_zones(&self) -> usize {
        self.zone_offset[self.sensors.len()]
    }

    /// Index in a frame of sensor `s`'s first zone. Panics if `s > sensors().len()`.
    pub fn zone_offset(&self, s: usize) -> usize {
        self.zone_offset[s]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn links(name: &str) -> Option<usize> {
        match name {
            "panda_link3" => Some(3),
            "panda_link5" => Some(5),
            "panda_hand" => Some(8),
            _ => None,
        }
    }

    fn fixture(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/calibration")
            .join(name)
    }

    const HEADER: &str =
        "[skin]\nname = \"t\"\nbaseline = 10000\nmin_raw = 1000\nmax_raw = 35000\n";

    fn skin(body: &str) -> Result<SkinCalibration, CalibrationError> {
        SkinCalibration::from_str(&format!("{HEADER}{body}"), Path::new("mem.toml"), &links)
    }

    #[test]
    fn line_column_counts_chars() {
        let t = "ab\ncdé\nxyz";
        assert_eq!(line_column(t, 0), (1, 1));
        assert_eq!(line_column(t, 3), (2, 1));
        // 'é' is two bytes; 'x' is at byte 8 → line 3 col 1.
        assert_eq!(line_column(t, 8), (3, 1));
        assert_eq!(line_column(t, 7), (2, 4));
    }

    #[test]
    fn valid_skin_fixture_loads() {
        let c = SkinCalibration::load(&fixture("valid-skin.toml"), &links).unwrap();
        assert_eq!(c.name(), "test_skin");
        assert_eq!(c.len(), 13);
        assert_eq!(c.patches().len(), 2);
        assert_eq!(c.patches()[0].link, 5);
        assert_eq!(c.patches()[0].taxels, 0..9);
        assert_eq!(c.patches()[1].link, 8);
        assert_eq!(c.patches()[1].taxels, 9..13);
        assert_eq!(c.neighbours(4), &[1, 3, 5, 7]);
        // Cross-link neighbour at the patch boundary.
        assert_eq!(c.neighbours(2), &[1, 5, 9]);
        assert_eq!(c.neighbours(9), &[2, 10, 11]);
        for t in c.taxels() {
            assert!((t.normal.norm() - 1.0).abs() < 1e-12);
        }
        assert_eq!(c.pitch(), Some(0.0075));
    }

    #[test]
    fn invalid_skin_fixture_names_line_and_taxel() {
        let e = SkinCalibration::load(&fixture("invalid-skin.toml"), &links).unwrap_err();
        let msg = e.to_string();
        // Taxel 1 lists 2 but taxel 2 does not list 1; the list is on line 11.
        assert!(
            matches!(&e, CalibrationError::Taxel { id: 1, at, .. } if at.line_column.map(|l| l.0) == Some(11)),
            "{msg}"
        );
        assert!(msg.contains("invalid-skin.toml:11:"), "{msg}");
        assert!(msg.contains("symmetric"), "{msg}");
    }

    #[test]
    fn skin_errors() {
        let t0 = "{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }";
        // Unknown link, with line:column of the link value.
        let e = skin(&format!(
            "[[patch]]\nname = \"p\"\nlink = \"nope\"\ntaxels = [{t0}]\n"
        ))
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "mem.toml:8:8: patch 'p': unknown link 'nope'"
        );
        // Ids must start at 0.
        let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 1, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }]\n").unwrap_err();
        assert!(matches!(e, CalibrationError::Taxel { id: 1, .. }), "{e}");
        assert!(e.to_string().contains("expected id 0"), "{e}");
        // Non-unit normal.
        let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.1] }]\n").unwrap_err();
        assert!(e.to_string().contains("normal has length"), "{e}");
        // Nearly-unit normal is accepted and renormalised.
        let c = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.7071, 0.7071, 0.0] }]\n").unwrap();
        assert!((c.taxels()[0].normal.norm() - 1.0).abs() < 1e-15);
        // Neighbour out of range.
        let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0], neighbours = [3] }]\n").unwrap_err();
        assert!(e.to_string().contains("out of range"), "{e}");
        // Self neighbour.
        let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0], neighbours = [0] }]\n").unwrap_err();
        assert!(e.to_string().contains("itself"), "{e}");
        // Unknown key, with position.
        let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ncolour = 1\n").unwrap_err();
        assert!(matches!(e, CalibrationError::Parse { .. }), "{e}");
        assert!(e.to_string().starts_with("mem.toml:9:"), "{e}");
        assert!(e.to_string().contains("colour"), "{e}");
        // Baseline outside the range.
        let e = SkinCalibration::from_str(
            "[skin]\nname = \"t\"\nbaseline = 500\nmin_raw = 1000\nmax_raw = 35000\n",
            Path::new("mem.toml"),
            &links,
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("mem.toml:3:12: baseline"), "{e}");
        // Baseline not a u16.
        let e = SkinCalibration::from_str(
            "[skin]\nname = \"t\"\nbaseline = 70000\nmin_raw = 1000\nmax_raw = 35000\n",
            Path::new("mem.toml"),
            &links,
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("mem.toml:3:"), "{e}");
    }

    #[test]
    fn valid_tof_fixture_loads() {
        let c = TofCalibration::load(&fixture("valid-tof.toml"), &links).unwrap();
        let s = c.sensors();
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].zones, s[1].zones), (8, 4));
        assert_eq!(
            (s[0].fov_deg, s[0].max_range, s[0].rate_hz),
            (45.0, 4.0, 15.0)
        );
        assert_eq!(s[1].rate_hz, 60.0);
        assert_eq!(c.total_zones(), 64 + 16);
        assert_eq!(c.zone_offset(1), 64);
        assert_eq!(s[0].link, 3);
        // Sensor 1: rpy = (0, π/2, 0): its viewing axis z is the link's +x.
        let z = s[1].pose.rotation * Vector3::z();
        assert!((z - Vector3::x()).norm() < 1e-12, "{z}");
    }

    #[test]
    fn rpy_convention_is_urdf() {
        // R = Rz(y)·Ry(p)·Rx(r), checked on basis vectors: roll π/2 then yaw π/2.
        let r = rotation_from_rpy([
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
        ]);
        // Rx(π/2) y = z; Rz(π/2) z = z.
        assert!((r * Vector3::y() - Vector3::z()).norm() < 1e-12);
        // Rx(π/2) x = x; Rz(π/2) x = y.
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn tof_errors() {
        let f = |body: &str| TofCalibration::from_str(body, Path::new("s.toml"), &links);
        let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link9\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "s.toml:3:8: sensor 'a': unknown link 'panda_link9'"
        );
        let e = f("[defaults]\nzones = 0\n[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("s.toml:2:9: sensor 'a': zones = 0"),
            "{e}"
        );
        let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\nfov_deg = 200.0\n").unwrap_err();
        assert!(e.to_string().contains("fov_deg"), "{e}");
        let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n").unwrap_err();
        assert!(e.to_string().starts_with("s.toml:4:"), "{e}");
        let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\nmode = 1\n").unwrap_err();
        assert!(e.to_string().contains("mode"), "{e}");
        let e = f("[defaults]\nzones = 8\n").unwrap_err();
        assert!(e.to_string().contains("no [[tof]]"), "{e}");
        let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("s.toml:7:8: sensor 'a': duplicate"),
            "{e}"
        );
    }
}
