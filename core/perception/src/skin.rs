//! Tactile skin → contacts (paper Section II-A, Fig. 2).
//!
//! Per frame: clamp each raw value into the calibration's effective range,
//! subtract the baseline, keep taxels more than `threshold` counts above it,
//! and group the kept taxels into connected components of the neighbour graph
//! restricted to one link. Each component with at least `min_taxels` taxels is
//! one [`PsContact`]: force = Σ(raw − baseline), point = force-weighted
//! centroid, normal = −(force-weighted mean outward normal), both in the base
//! frame.

use nalgebra::{Isometry3, Point3, Vector3};
use priostack_abi::PsContact;

use super::{PerceptionError, SkinCalibration, TactileFrameRef};

/// Contact extraction parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkinParams {
    /// Counts above baseline for a taxel to be active (strictly more); finite, ≥ 0.
    pub threshold: f64,
    /// Smallest number of taxels of a contact (0 acts as 1).
    pub min_taxels: usize,
}

impl Default for SkinParams {
    /// The shipped stacks' values: 150 counts, one taxel.
    fn default() -> Self {
        SkinParams {
            threshold: 150.0,
            min_taxels: 1,
        }
    }
}

const OFF: u8 = 0;
const ACTIVE: u8 = 1;
const DONE: u8 = 2;

/// Turns tactile frames into contacts; all buffers sized at construction.
#[derive(Clone, Debug)]
pub struct ContactExtractor {
    params: SkinParams,
    counts_per_newton: Option<f64>,
    baseline: f64,
    min_raw: u16,
    max_raw: u16,
    link: Vec<u32>,
    position: Vec<Point3<f64>>,
    normal: Vec<Vector3<f64>>,
    // Same-link neighbour graph, CSR.
    adj_start: Vec<usize>,
    adj: Vec<u32>,
    // Number of link frames `process` needs (max link index + 1).
    links_needed: usize,
    max_contacts: usize,
    value: Vec<f64>,
    state: Vec<u8>,
    stack: Vec<u32>,
}

impl ContactExtractor {
    /// Builds the extractor for one skin calibration.
    pub fn new(calib: &SkinCalibration, params: SkinParams) -> Self {
        let counts_per_newton = calib.counts_per_newton();
        let n = calib.len();
        let taxels = calib.taxels();
        let mut adj_start = Vec::with_capacity(n + 1);
        let mut adj = Vec::new();
        adj_start.push(0);
        for (a, t) in taxels.iter().enumerate() {
            // Cross-link edges are dropped: a contact belongs to one link.
            adj.extend(
                calib
                    .neighbours(a)
                    .iter()
                    .copied()
                    .filter(|&b| taxels[b as usize].link == t.link),
            );
            adj_start.push(adj.len());
        }
        Self {
            params,
            counts_per_newton,
            baseline: f64::from(calib.baseline()),
            min_raw: calib.min_raw(),
            max_raw: calib.max_raw(),
            link: taxels.iter().map(|t| t.link as u32).collect(),
            position: taxels.iter().map(|t| Point3::from(t.position)).collect(),
            normal: taxels.iter().map(|t| t.normal).collect(),
            adj_start,
            adj,
            links_needed: taxels.iter().map(|t| t.link + 1).max().unwrap_or(0),
            max_contacts: n / params.min_taxels.max(1),
            value: vec![0.0; n],
            state: vec![OFF; n],
            stack: Vec::with_capacity(n),
        }
    }

    /// The calibration's physical scale (raw counts per newton), if declared.
    pub fn counts_per_newton(&self) -> Option<f64> {
        self.counts_per_newton
    }

    /// Upper bound on the contacts of one frame: the capacity `process`
    /// requires of its output `Vec`.
    pub fn max_contacts(&self) -> usize {
        self.max_contacts
    }

    /// An empty output `Vec` with [`max_contacts`](Self::max_contacts) capacity.
    pub fn new_output(&self) -> Vec<PsContact> {
        Vec::with_capacity(self.max_contacts)
    }

    /// Number of taxels (= expected frame length).
    pub fn taxels(&self) -> usize {
        self.link.len()
    }

    /// The parameters.
    pub fn params(&self) -> SkinParams {
        self.params
    }

    /// Extracts the contacts of `frame` into `out` (cleared first; never
    /// grown) and returns their number. Contacts are ordered by their lowest
    /// taxel id. `link_frames[l]` is base ← link `l`.
    pub fn process(
        &mut self,
        frame: TactileFrameRef<'_>,
        link_frames: &[Isometry3<f64>],
        out: &mut Vec<PsContact>,
    ) -> Result<usize, PerceptionError> {
        let threshold = self.params.threshold;
        if !(threshold.is_finite() && threshold >= 0.0) {
            return Err(PerceptionError::InvalidParam {
                name: "threshold",
                value: threshold,
                rule: "finite and >= 0",
            });
        }
        let n = self.link.len();
        if frame.raw.len() != n {
            return Err(PerceptionError::FrameLength {
                what: "tactile frame",
                expected: n,
                got: frame.raw.len(),
            });
        }
        if link_frames.len() < self.links_needed {
            return Err(PerceptionError::MissingLinkFrame {
                what: "taxel",
                link: self.links_needed - 1,
                frames: link_frames.len(),
            });
        }
        if out.capacity() < self.max_contacts {
            return Err(PerceptionError::OutputCapacity {
                capacity: out.capacity(),
                needed: self.max_contacts,
            });
        }
        out.clear();

        for (k, &raw) in frame.raw.iter().enumerate() {
            // Readings outside the effective range are saturated, not trusted beyond it.
            let v = f64::from(raw.clamp(self.min_raw, self.max_raw)) - self.baseline;
            self.value[k] = v;
            self.state[k] = if v > threshold { ACTIVE } else { OFF };
        }

        let min_taxels = self.params.min_taxels.max(1);
        for seed in 0..n {
            if self.state[seed] != ACTIVE {
                continue;
            }
            self.state[seed] = DONE;
            self.stack.clear();
            self.stack.push(seed as u32);
            let mut force = 0.0;
            let mut moment = Vector3::zeros();
            let mut normal_sum = Vector3::zeros();
            let mut count = 0usize;
            let mut strongest = seed;
            // Depth-first over active same-link neighbours; each taxel is pushed
            // once (when it turns DONE), so the stack never exceeds n.
            while let Some(p) = self.stack.pop() {
                let p = p as usize;
                let f = self.value[p];
                force += f;
                moment += self.position[p].coords * f;
                normal_sum += self.normal[p] * f;
                count += 1;
                if f > self.value[strongest] {
                    strongest = p;
                }
                for &q in &self.adj[self.adj_start[p]..self.adj_start[p + 1]] {
                    if self.state[q as usize] == ACTIVE {
                        self.state[q as usize] = DONE;
                        self.stack.push(q);
                    }
                }
            }
            if count < min_taxels {
                continue;
            }
            let link = self.link[seed];
            let pose = &link_frames[link as usize];
            let centroid = pose * Point3::from(moment / force);
            // Opposite normals can cancel; fall back to the strongest taxel's.
            let outward = normal_sum
                .try_normalize(1e-12 * force)
                .unwrap_or(self.normal[strongest]);
            let inward = -(pose.rotation * outward);
            debug_assert!(out.len() < out.capacity());
            out.push(PsContact {
                link,
                taxels: count as u32,
                point: [centroid.x, centroid.y, centroid.z],
                normal: [inward.x, inward.y, inward.z],
                force,
            });
        }
        Ok(out.len())
    }
}

#[cfg(test)]
#[path = "skin_tests.rs"]
mod tests;
