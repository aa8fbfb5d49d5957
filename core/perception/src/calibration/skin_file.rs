//! The skin calibration file: taxels (link, position, normal, neighbours)
//! per patch, validated with `file:line:column` errors.

use std::ops::Range;

use nalgebra::Vector3;
use serde::Deserialize;
use toml::Spanned;

use super::{
    CalibrationError, CalibrationFile, LinkIndex, Location, NORMAL_TOLERANCE, Result, Spans,
    finite3,
};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
/// The skin file as serde reads it (fields private).
#[doc(hidden)]
pub struct RawSkinFile {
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
    counts_per_newton: Option<Spanned<f64>>,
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

/// A validated skin calibration (see the [crate docs](crate) for the file).
#[derive(Clone, Debug)]
pub struct SkinCalibration {
    name: String,
    baseline: u16,
    min_raw: u16,
    max_raw: u16,
    pitch: Option<f64>,
    taxel_diameter: Option<f64>,
    counts_per_newton: Option<f64>,
    patches: Vec<SkinPatch>,
    taxels: Vec<Taxel>,
    // Neighbours in CSR form, each list sorted: neighbours of k are
    // `neighbour_ids[neighbour_start[k]..neighbour_start[k + 1]]`.
    neighbour_start: Vec<usize>,
    neighbour_ids: Vec<u32>,
}

impl CalibrationFile for SkinCalibration {
    type Raw = RawSkinFile;

    fn validate(raw: RawSkinFile, spans: &Spans<'_>, link_index: &LinkIndex<'_>) -> Result<Self> {
        let at = |span: Range<usize>| spans.at(span);
        check_header(&raw.skin, &at)?;
        let n: usize = raw.patch.iter().map(|p| p.taxels.len()).sum();
        let mut taxels = TaxelTable::with_capacity(raw.patch.len(), n);
        for (pi, p) in raw.patch.iter().enumerate() {
            taxels.add_patch(pi, p, n, link_index, &at)?;
        }
        let h = &raw.skin;
        let calib = Self {
            name: h.name.clone(),
            baseline: *h.baseline.get_ref(),
            min_raw: *h.min_raw.get_ref(),
            max_raw: *h.max_raw.get_ref(),
            pitch: h.pitch.as_ref().map(|v| *v.get_ref()),
            taxel_diameter: h.taxel_diameter.as_ref().map(|v| *v.get_ref()),
            counts_per_newton: h.counts_per_newton.as_ref().map(|v| *v.get_ref()),
            patches: taxels.patches,
            taxels: taxels.taxels,
            neighbour_start: taxels.neighbour_start,
            neighbour_ids: taxels.neighbour_ids,
        };
        calib.check_symmetric(&taxels.neighbour_span, &at)?;
        Ok(calib)
    }
}

impl SkinCalibration {
    /// Every neighbour relation must go both ways.
    fn check_symmetric(
        &self,
        spans: &[Range<usize>],
        at: &dyn Fn(Range<usize>) -> Location,
    ) -> Result<()> {
        for (a, span) in spans.iter().enumerate() {
            for &b in self.neighbours(a) {
                if self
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
        Ok(())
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

    /// The skin's physical scale, if the file declares it: raw counts above
    /// baseline per newton pressing on one taxel.
    pub fn counts_per_newton(&self) -> Option<f64> {
        self.counts_per_newton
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

/// The `[skin]` header's ranges: `min_raw < max_raw`, the baseline inside,
/// positive informative lengths.
fn check_header(h: &RawSkinHeader, at: &dyn Fn(Range<usize>) -> Location) -> Result<()> {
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
    if let Some(v) = &h.counts_per_newton
        && !(v.get_ref().is_finite() && *v.get_ref() > 0.0)
    {
        return Err(CalibrationError::Invalid {
            at: at(v.span()),
            message: format!(
                "counts_per_newton must be a finite number > 0 (raw counts per newton), found {}",
                v.get_ref()
            ),
        });
    }
    Ok(())
}

/// Patches and taxels as they are read, neighbours in CSR form.
struct TaxelTable {
    patches: Vec<SkinPatch>,
    taxels: Vec<Taxel>,
    neighbour_start: Vec<usize>,
    neighbour_ids: Vec<u32>,
    /// Span of each taxel's neighbour list, for the symmetry check's message.
    neighbour_span: Vec<Range<usize>>,
}

impl TaxelTable {
    fn with_capacity(patches: usize, taxels: usize) -> TaxelTable {
        TaxelTable {
            patches: Vec::with_capacity(patches),
            taxels: Vec::with_capacity(taxels),
            neighbour_start: {
                let mut v = Vec::with_capacity(taxels + 1);
                v.push(0);
                v
            },
            neighbour_ids: Vec::new(),
            neighbour_span: Vec::with_capacity(taxels),
        }
    }

    /// Patch `pi` of a file of `n` taxels.
    fn add_patch(
        &mut self,
        pi: usize,
        p: &RawPatch,
        n: usize,
        link_index: &LinkIndex<'_>,
        at: &dyn Fn(Range<usize>) -> Location,
    ) -> Result<()> {
        if let Some(prev) = self.patches.iter().find(|q| q.name == *p.name.get_ref()) {
            return Err(CalibrationError::Invalid {
                at: at(p.name.span()),
                message: format!("duplicate patch name '{}'", prev.name),
            });
        }
        let link = link_index(p.link.get_ref()).ok_or_else(|| CalibrationError::UnknownLink {
            at: at(p.link.span()),
            owner: format!("patch '{}'", p.name.get_ref()),
            link: p.link.get_ref().clone(),
        })?;
        let first = self.taxels.len();
        for t in &p.taxels {
            self.add_taxel(t, pi, link, n, at)?;
        }
        self.patches.push(SkinPatch {
            name: p.name.get_ref().clone(),
            link_name: p.link.get_ref().clone(),
            link,
            taxels: first..self.taxels.len(),
        });
        Ok(())
    }

    fn add_taxel(
        &mut self,
        t: &Spanned<RawTaxel>,
        patch: usize,
        link: usize,
        n: usize,
        at: &dyn Fn(Range<usize>) -> Location,
    ) -> Result<()> {
        let t_span = t.span();
        let t = t.get_ref();
        let id = *t.id.get_ref();
        let expected = self.taxels.len();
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
                        return Err(taxel_err(nb.span(), "lists itself as a neighbour".into()));
                    }
                    list.push(b as u32);
                }
                nb.span()
            }
            None => t_span,
        };
        list.sort_unstable();
        if let Some(w) = list.windows(2).find(|w| w[0] == w[1]) {
            return Err(taxel_err(span, format!("neighbour {} listed twice", w[0])));
        }
        self.neighbour_ids.extend_from_slice(&list);
        self.neighbour_start.push(self.neighbour_ids.len());
        self.neighbour_span.push(span);
        self.taxels.push(Taxel {
            link,
            patch,
            position: Vector3::from(*t.position.get_ref()),
            normal: normal / len,
        });
        Ok(())
    }
}
