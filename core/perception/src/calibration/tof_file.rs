//! The ToF ring file: each sensor's link, mounting pose and zone grid,
//! validated with `file:line:column` errors.

use std::ops::Range;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use toml::Spanned;

use super::{CalibrationError, CalibrationFile, LinkIndex, Result, Spans, finite3};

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
/// The ToF file as serde reads it (fields private).
#[doc(hidden)]
pub struct RawTofFile {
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

/// A validated ToF calibration (see the [crate docs](crate) for the file).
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

impl CalibrationFile for TofCalibration {
    type Raw = RawTofFile;

    fn validate(raw: RawTofFile, spans: &Spans<'_>, link_index: &LinkIndex<'_>) -> Result<Self> {
        let at = |span: Range<usize>| spans.at(span);
        let d = &raw.defaults;

        if raw.tof.is_empty() {
            return Err(CalibrationError::Invalid {
                at: spans.file(),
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
}

impl TofCalibration {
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
