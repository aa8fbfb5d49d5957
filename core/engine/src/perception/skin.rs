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

const OFF: u8 = 0;
const ACTIVE: u8 = 1;
const DONE: u8 = 2;

/// Turns tactile frames into contacts; all buffers sized at construction.
#[derive(Clone, Debug)]
pub struct ContactExtractor {
    params: SkinParams,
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
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::path::{Path, PathBuf};

    fn links(name: &str) -> Option<usize> {
        match name {
            "panda_link5" => Some(5),
            "panda_hand" => Some(8),
            _ => None,
        }
    }

    fn fixture() -> SkinCalibration {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/calibration/valid-skin.toml");
        SkinCalibration::load(&p, &links).unwrap()
    }

    /// link5: rotated +90° about z and moved to (1, 2, 3); hand: moved to (0.5, 0, 0.5).
    fn frames() -> Vec<Isometry3<f64>> {
        let mut f = vec![Isometry3::identity(); 9];
        f[5] = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        f[8] = Isometry3::translation(0.5, 0.0, 0.5);
        f
    }

    fn raw(deltas: &[(usize, i32)]) -> Vec<u16> {
        let mut r = vec![10000u16; 13];
        for &(k, d) in deltas {
            r[k] = (10000 + d).clamp(0, 65535) as u16;
        }
        r
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    fn params(min_taxels: usize) -> SkinParams {
        SkinParams {
            threshold: 500.0,
            min_taxels,
        }
    }

    #[test]
    fn one_blob() {
        let c = fixture();
        let mut ex = ContactExtractor::new(&c, params(1));
        let mut out = ex.new_output();
        // 4, 1, 5 active; 8 below threshold; 0 below baseline.
        let r = raw(&[(4, 3000), (1, 1000), (5, 1000), (8, 400), (0, -5000)]);
        let n = ex
            .process(TactileFrameRef { raw: &r }, &frames(), &mut out)
            .unwrap();
        assert_eq!(n, 1);
        let k = out[0];
        assert_eq!((k.link, k.taxels, k.force), (5, 3, 5000.0));
        // Link frame centroid (0.0015, 0.065, -0.2015) → base (1 - y, 2 + x, 3 + z).
        assert!(close(k.point, [0.935, 2.0015, 2.7985]), "{:?}", k.point);
        // Outward +y of link5 is base −x; the force points into the body: +x.
        assert!(close(k.normal, [1.0, 0.0, 0.0]), "{:?}", k.normal);
    }

    #[test]
    fn two_separated_blobs_and_min_taxels() {
        let c = fixture();
        let r = raw(&[(0, 2000), (7, 1000), (8, 1500)]);
        let mut ex = ContactExtractor::new(&c, params(1));
        let mut out = ex.new_output();
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Ok(2)
        );
        assert_eq!((out[0].taxels, out[0].force), (1, 2000.0));
        // Taxel 0 at link (-0.0075, 0.065, -0.2075).
        assert!(
            close(out[0].point, [0.935, 1.9925, 2.7925]),
            "{:?}",
            out[0].point
        );
        assert_eq!((out[1].taxels, out[1].force), (2, 2500.0));
        // x = (0·1000 + 0.0075·1500)/2500 = 0.0045, z = -0.1925.
        assert!(
            close(out[1].point, [0.935, 2.0045, 2.8075]),
            "{:?}",
            out[1].point
        );

        let mut ex = ContactExtractor::new(&c, params(2));
        assert_eq!(ex.max_contacts(), 6);
        let mut out = ex.new_output();
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Ok(1)
        );
        assert_eq!(out[0].force, 2500.0);
    }

    #[test]
    fn noise_below_threshold_gives_no_contact() {
        let c = fixture();
        let mut ex = ContactExtractor::new(&c, params(1));
        let mut out = ex.new_output();
        out.push(PsContact::default()); // stale content must be cleared
        let r = vec![10400u16; 13];
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Ok(0)
        );
        assert!(out.is_empty());
        // Exactly at threshold is not active either.
        let r = vec![10500u16; 13];
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Ok(0)
        );
    }

    #[test]
    fn blob_across_links_does_not_merge() {
        let c = fixture();
        let mut ex = ContactExtractor::new(&c, params(1));
        let mut out = ex.new_output();
        // 2 (link5) and 9 (hand) are calibration neighbours; 10 is 9's neighbour.
        let r = raw(&[(2, 1000), (9, 1000), (10, 1000)]);
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Ok(2)
        );
        assert_eq!((out[0].link, out[0].taxels), (5, 1));
        assert_eq!((out[1].link, out[1].taxels, out[1].force), (8, 2, 2000.0));
        assert!(
            close(out[1].point, [0.50375, 0.0, 0.55]),
            "{:?}",
            out[1].point
        );
        assert!(
            close(out[1].normal, [0.0, 0.0, -1.0]),
            "{:?}",
            out[1].normal
        );
    }

    #[test]
    fn saturated_readings_are_clamped() {
        let c = fixture();
        let mut ex = ContactExtractor::new(&c, params(1));
        let mut out = ex.new_output();
        let mut r = vec![10000u16; 13];
        r[11] = 60000;
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Ok(1)
        );
        assert_eq!(out[0].force, 25000.0);
    }

    #[test]
    fn input_errors() {
        let c = fixture();
        let mut ex = ContactExtractor::new(&c, params(1));
        let mut out = ex.new_output();
        let r = vec![10000u16; 12];
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Err(PerceptionError::FrameLength {
                what: "tactile frame",
                expected: 13,
                got: 12
            })
        );
        let r = vec![10000u16; 13];
        assert!(matches!(
            ex.process(TactileFrameRef { raw: &r }, &frames()[..8], &mut out),
            Err(PerceptionError::MissingLinkFrame {
                link: 8,
                frames: 8,
                ..
            })
        ));
        let mut small = Vec::with_capacity(2);
        assert!(matches!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut small),
            Err(PerceptionError::OutputCapacity { needed: 13, .. })
        ));
        let mut ex = ContactExtractor::new(
            &c,
            SkinParams {
                threshold: f64::NAN,
                min_taxels: 1,
            },
        );
        assert!(matches!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Err(PerceptionError::InvalidParam {
                name: "threshold",
                ..
            })
        ));
    }

    /// A w×h grid on one link with 4-neighbourhood, normals +z.
    fn grid(w: usize, h: usize) -> SkinCalibration {
        let mut s = String::from(
            "[skin]\nname = \"grid\"\nbaseline = 10000\nmin_raw = 1000\nmax_raw = 35000\n[[patch]]\nname = \"g\"\nlink = \"panda_link5\"\ntaxels = [\n",
        );
        for r in 0..h {
            for c in 0..w {
                let id = r * w + c;
                let mut nb = Vec::new();
                if c > 0 {
                    nb.push(id - 1);
                }
                if c + 1 < w {
                    nb.push(id + 1);
                }
                if r > 0 {
                    nb.push(id - w);
                }
                if r + 1 < h {
                    nb.push(id + w);
                }
                s += &format!(
                    "{{ id = {id}, position = [{}, {}, 0.0], normal = [0.0, 0.0, 1.0], neighbours = {nb:?} }},\n",
                    c as f64 * 0.0075,
                    r as f64 * 0.0075
                );
            }
        }
        s += "]\n";
        SkinCalibration::from_str(&s, Path::new("grid.toml"), &links).unwrap()
    }

    /// Union-find reference: number of 4-connected components of `active`.
    fn components(w: usize, h: usize, active: &[bool]) -> usize {
        let mut parent: Vec<usize> = (0..w * h).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        for r in 0..h {
            for c in 0..w {
                let id = r * w + c;
                for other in [(c + 1 < w).then(|| id + 1), (r + 1 < h).then(|| id + w)]
                    .into_iter()
                    .flatten()
                {
                    if active[id] && active[other] {
                        let (a, b) = (find(&mut parent, id), find(&mut parent, other));
                        parent[a] = b;
                    }
                }
            }
        }
        (0..w * h)
            .filter(|&k| active[k] && find(&mut parent, k) == k)
            .count()
    }

    #[test]
    fn output_capacity_is_never_exceeded() {
        let (w, h) = (10, 10);
        let c = grid(w, h);
        let mut ex = ContactExtractor::new(&c, params(1));
        let mut out = ex.new_output();
        let cap = out.capacity();
        let ptr = out.as_ptr();
        // Checkerboard: 50 isolated taxels, the worst case for 4-neighbourhood.
        let r: Vec<u16> = (0..w * h)
            .map(|k| {
                if (k / w + k % w) % 2 == 0 {
                    12000
                } else {
                    10000
                }
            })
            .collect();
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Ok(50)
        );
        // All active: one contact of 100 taxels.
        let r = vec![12000u16; w * h];
        assert_eq!(
            ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
            Ok(1)
        );
        assert_eq!(out[0].taxels, 100);
        // Random patterns against a union-find reference.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let p = rng.random_range(0.0..1.0);
            let active: Vec<bool> = (0..w * h).map(|_| rng.random_bool(p)).collect();
            let r: Vec<u16> = active
                .iter()
                .map(|&a| {
                    if a {
                        rng.random_range(10501..35000)
                    } else {
                        rng.random_range(9000..10500)
                    }
                })
                .collect();
            let n = ex
                .process(TactileFrameRef { raw: &r }, &frames(), &mut out)
                .unwrap();
            assert_eq!(n, components(w, h, &active));
            let total: f64 = r
                .iter()
                .filter(|&&v| v > 10500)
                .map(|&v| f64::from(v) - 10000.0)
                .sum();
            let got: f64 = out.iter().map(|c| c.force).sum();
            assert!((total - got).abs() < 1e-6);
            assert_eq!(
                out.iter().map(|c| c.taxels as usize).sum::<usize>(),
                active.iter().filter(|&&a| a).count()
            );
            assert_eq!((out.capacity(), out.as_ptr()), (cap, ptr));
        }
    }
}
