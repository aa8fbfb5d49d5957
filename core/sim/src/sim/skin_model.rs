//! The skin model: taxels inside a box feel the box's force, a share of it
//! spreads to their neighbours, and raw counts (baseline + sensitivity ·
//! force + noise, clamped to the calibration's range) are rendered at the
//! skin's rate.

use super::*;

/// Taxels of one link, contiguous ids, with a link-frame bounding sphere for culling.
pub(super) struct SkinGroup {
    pub(super) link: usize,
    pub(super) taxels: std::ops::Range<usize>,
    pub(super) center: Point3<f64>,
    pub(super) radius: f64,
}

pub(super) struct Skin {
    pub(super) link: Vec<usize>,
    pub(super) position: Vec<Point3<f64>>,
    pub(super) groups: Vec<SkinGroup>,
    pub(super) neighbour_start: Vec<usize>,
    pub(super) neighbour_ids: Vec<u32>,
    pub(super) baseline: f64,
    pub(super) min_raw: f64,
    pub(super) max_raw: f64,
    pub(super) depth: Vec<f64>,
    pub(super) force: Vec<f64>,
    pub(super) spread: Vec<f64>,
    pub(super) raw: Vec<u16>,
    /// Taxels inside a box at the latest skin frame (capacity: all taxels).
    pub(super) active: Vec<u32>,
    pub(super) any_force: bool,
    pub(super) sequence: u64,
    pub(super) stamp: f64,
    pub(super) next_due: f64,
}

impl Simulator {
    pub(super) fn build_skin(cal: &SkinCalibration, links: usize) -> Result<Skin, SimError> {
        let n = cal.len();
        let mut groups: Vec<SkinGroup> = Vec::new();
        for (id, t) in cal.taxels().iter().enumerate() {
            if t.link >= links {
                return Err(SimError::BadLink {
                    what: format!("skin \"{}\" taxel {id}", cal.name()),
                    link: t.link,
                    links,
                });
            }
            match groups.last_mut() {
                Some(g) if g.link == t.link => g.taxels.end = id + 1,
                _ => groups.push(SkinGroup {
                    link: t.link,
                    taxels: id..id + 1,
                    center: Point3::origin(),
                    radius: 0.0,
                }),
            }
        }
        for g in &mut groups {
            let ts = &cal.taxels()[g.taxels.clone()];
            let mean = ts.iter().map(|t| t.position).sum::<Vector3<f64>>() / ts.len() as f64;
            g.center = Point3::from(mean);
            g.radius = ts
                .iter()
                .map(|t| (t.position - mean).norm())
                .fold(0.0, f64::max);
        }
        let mut neighbour_start = Vec::with_capacity(n + 1);
        let mut neighbour_ids = Vec::new();
        neighbour_start.push(0);
        for id in 0..n {
            neighbour_ids.extend_from_slice(cal.neighbours(id));
            neighbour_start.push(neighbour_ids.len());
        }
        Ok(Skin {
            link: cal.taxels().iter().map(|t| t.link).collect(),
            position: cal
                .taxels()
                .iter()
                .map(|t| Point3::from(t.position))
                .collect(),
            groups,
            neighbour_start,
            neighbour_ids,
            baseline: f64::from(cal.baseline()),
            min_raw: f64::from(cal.min_raw()),
            max_raw: f64::from(cal.max_raw()),
            depth: vec![0.0; n],
            force: vec![0.0; n],
            spread: vec![0.0; n],
            raw: vec![cal.baseline(); n],
            active: Vec::with_capacity(n),
            any_force: false,
            sequence: 0,
            stamp: 0.0,
            next_due: 0.0,
        })
    }

    pub(super) fn render_skin(&mut self) {
        self.update_taxels();
        let Some(skin) = &mut self.skin else { return };
        if skin.any_force {
            // A taxel keeps (1 − spread) of its force and shares the rest equally with
            // its neighbours, so the total is conserved and a contact widens by one ring.
            let spread = self.config.skin_spread;
            for i in 0..skin.force.len() {
                let nb = &skin.neighbour_ids[skin.neighbour_start[i]..skin.neighbour_start[i + 1]];
                let keep = if nb.is_empty() { 1.0 } else { 1.0 - spread };
                skin.spread[i] = keep * skin.force[i];
            }
            for i in 0..skin.force.len() {
                let nb = &skin.neighbour_ids[skin.neighbour_start[i]..skin.neighbour_start[i + 1]];
                if nb.is_empty() || skin.force[i] == 0.0 {
                    continue;
                }
                let share = spread * skin.force[i] / nb.len() as f64;
                for &j in nb {
                    skin.spread[j as usize] += share;
                }
            }
        } else {
            skin.spread.fill(0.0);
        }
        let sigma = self.config.tactile_noise_sigma;
        let gain = self.config.skin_sensitivity;
        for (raw, &f) in skin.raw.iter_mut().zip(&skin.spread) {
            let noise: f64 = self.skin_rng.sample(StandardNormal);
            let v = skin.baseline + gain * f + sigma * noise;
            *raw = v.round().clamp(skin.min_raw, skin.max_raw) as u16;
        }
        skin.stamp = self.time;
        if self.steps > 0 || skin.sequence > 0 {
            skin.sequence += 1;
        }
        skin.next_due += 1.0 / self.config.skin_rate_hz;
    }
}
