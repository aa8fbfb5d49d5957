//! DBSCAN (Ester et al., paper ref. \[26\]) over 3-D points with a uniform grid.
//!
//! Points are binned into cubic cells of side `eps`; a point's `eps`-ball lies
//! in its own and the 26 adjacent cells, so a region query looks at those
//! cells only and the cost is near-linear in the number of points for bounded
//! density. Cells are hashed into a table of `2·max_points` (rounded up to a
//! power of two) buckets and points are counting-sorted by bucket; every
//! buffer is sized in [`Dbscan::new`], so [`Dbscan::run`] never allocates.
//!
//! Semantics are the textbook ones: a point is a core point when at least
//! `min_points` points (itself included) lie within distance `eps` (≤); points
//! are visited in index order, a new cluster starts at each unvisited core
//! point, and a border point joins the first cluster that reaches it.

use nalgebra::Point3;

const UNVISITED: i32 = -2;
/// Label of a noise point.
pub const NOISE: i32 = -1;

/// Reusable DBSCAN workspace for up to `max_points` points.
#[derive(Clone, Debug)]
pub struct Dbscan {
    max_points: usize,
    mask: usize,
    cell: Vec<[i64; 3]>,
    bucket: Vec<u32>,
    bucket_start: Vec<u32>,
    order: Vec<u32>,
    /// Points and cells in bucket order, so a region query scans contiguous memory.
    sorted_point: Vec<[f64; 3]>,
    sorted_cell: Vec<[i64; 3]>,
    queue: Vec<u32>,
    /// Region-query result of the point being expanded.
    neighbours: Vec<u32>,
    cursor: Vec<u32>,
}

/// Bucket of a cell: a mixed hash of the (x, y) column plus z, so the three
/// cells z−1, z, z+1 of a column are adjacent buckets and a region query
/// reads 9 contiguous bucket ranges instead of 27 scattered ones.
#[inline]
fn column_hash(x: i64, y: i64) -> u64 {
    // Odd multipliers, then a multiply-xorshift so the low bits the mask keeps
    // depend on all bits of both coordinates.
    let h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    let h = (h ^ (h >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^ (h >> 29)
}

#[inline]
fn bucket(c: [i64; 3], mask: usize) -> usize {
    (column_hash(c[0], c[1]).wrapping_add(c[2] as u64) as usize) & mask
}

impl Dbscan {
    /// A workspace for clouds of at most `max_points` points.
    pub fn new(max_points: usize) -> Self {
        let buckets = (2 * max_points).max(1).next_power_of_two();
        Self {
            max_points,
            mask: buckets - 1,
            cell: vec![[0; 3]; max_points],
            bucket: vec![0; max_points],
            bucket_start: vec![0; buckets + 1],
            order: vec![0; max_points],
            sorted_point: vec![[0.0; 3]; max_points],
            sorted_cell: vec![[0; 3]; max_points],
            queue: vec![0; max_points],
            neighbours: vec![0; max_points],
            cursor: vec![0; buckets],
        }
    }

    /// Largest cloud [`run`](Self::run) accepts.
    pub fn max_points(&self) -> usize {
        self.max_points
    }

    /// Clusters `points`; writes a label per point into `labels` (cluster
    /// index `0..k`, or [`NOISE`] = −1) and returns the number of clusters `k`.
    ///
    /// A non-finite or non-positive `eps` labels every point noise (returns
    /// 0); `min_points` 0 acts as 1. Points with a non-finite coordinate are
    /// noise.
    ///
    /// # Panics
    /// If `points.len() > max_points()` or `labels.len() != points.len()`
    /// (sizing errors of the caller, not input data).
    pub fn run(
        &mut self,
        points: &[Point3<f64>],
        eps: f64,
        min_points: usize,
        labels: &mut [i32],
    ) -> usize {
        let n = points.len();
        assert!(
            n <= self.max_points,
            "Dbscan::run: {n} points > max_points {}",
            self.max_points
        );
        assert_eq!(labels.len(), n, "Dbscan::run: labels length");
        if !(eps.is_finite() && eps > 0.0) {
            labels.fill(NOISE);
            return 0;
        }
        let min_points = min_points.max(1);
        let eps2 = eps * eps;
        let inv = 1.0 / eps;
        // A table of about 2n buckets (not 2·max_points) keeps small clouds'
        // bucket table in L1.
        let mask = (2 * n).max(4).next_power_of_two().min(self.mask + 1) - 1;

        // Bin: cell coordinates and bucket per point, counting sort by bucket.
        self.bucket_start[..mask + 2].fill(0);
        for (k, p) in points.iter().enumerate() {
            // `as` saturates (NaN → 0): such points fail every distance test.
            let c = [
                (p.x * inv).floor() as i64,
                (p.y * inv).floor() as i64,
                (p.z * inv).floor() as i64,
            ];
            self.cell[k] = c;
            let b = bucket(c, mask);
            self.bucket[k] = b as u32;
            self.bucket_start[b + 1] += 1;
        }
        for b in 0..=mask {
            self.bucket_start[b + 1] += self.bucket_start[b];
        }
        self.cursor[..=mask].copy_from_slice(&self.bucket_start[..=mask]);
        for (k, p) in points.iter().enumerate() {
            let b = self.bucket[k] as usize;
            let slot = self.cursor[b] as usize;
            self.order[slot] = k as u32;
            self.sorted_point[slot] = [p.x, p.y, p.z];
            self.sorted_cell[slot] = self.cell[k];
            self.cursor[b] += 1;
        }

        let grid = Grid {
            mask,
            cell: &self.cell[..n],
            bucket_start: &self.bucket_start,
            order: &self.order[..n],
            point: &self.sorted_point[..n],
            sorted_cell: &self.sorted_cell[..n],
        };
        let queue = &mut self.queue;
        let nb = &mut self.neighbours;
        labels.fill(UNVISITED);
        let mut clusters = 0usize;
        for i in 0..n {
            if labels[i] != UNVISITED {
                continue;
            }
            // One region query per visited point: its size decides core or
            // not, and the same list is expanded.
            let found = grid.region(points, i, eps2, nb);
            if found < min_points {
                labels[i] = NOISE;
                continue;
            }
            let c = clusters as i32;
            clusters += 1;
            labels[i] = c;
            // A point enters the queue only when it leaves UNVISITED, so at
            // most n entries are ever pushed.
            let mut tail = 0;
            expand(&nb[..found], labels, queue, &mut tail, c);
            let mut head = 0;
            while head < tail {
                let p = queue[head] as usize;
                head += 1;
                let found = grid.region(points, p, eps2, nb);
                if found < min_points {
                    continue; // border point: joins, is not expanded
                }
                expand(&nb[..found], labels, queue, &mut tail, c);
            }
        }
        clusters
    }
}

/// Labels the region `nb` of a core point with cluster `c`: unvisited points
/// join and are queued for expansion, noise points join as border points.
#[inline]
fn expand(nb: &[u32], labels: &mut [i32], queue: &mut [u32], tail: &mut usize, c: i32) {
    for &q in nb {
        let q = q as usize;
        if labels[q] == UNVISITED {
            labels[q] = c;
            queue[*tail] = q as u32;
            *tail += 1;
        } else if labels[q] == NOISE {
            labels[q] = c;
        }
    }
}

/// Read-only view of the binned cloud.
struct Grid<'a> {
    mask: usize,
    cell: &'a [[i64; 3]],
    bucket_start: &'a [u32],
    /// Original index of each bucket-ordered entry.
    order: &'a [u32],
    /// Coordinates and cell of each bucket-ordered entry.
    point: &'a [[f64; 3]],
    sorted_cell: &'a [[i64; 3]],
}

impl Grid<'_> {
    /// Writes the indices of every point within `eps` of point `i` (itself
    /// included) to `out` and returns how many.
    #[inline]
    fn region(&self, points: &[Point3<f64>], i: usize, eps2: f64, out: &mut [u32]) -> usize {
        let ci = self.cell[i];
        let pi = points[i];
        let mut found = 0;
        let z = ci[2];
        for dx in -1..=1 {
            for dy in -1..=1 {
                let (x, y) = (ci[0].wrapping_add(dx), ci[1].wrapping_add(dy));
                let b = (column_hash(x, y).wrapping_add(z as u64) as usize) & self.mask;
                // Buckets b−1, b, b+1 hold cells z−1, z, z+1 of this column
                // (and anything hashed there): one contiguous range unless it wraps.
                let mut scan = |lo: usize, hi: usize| {
                    for k in self.bucket_start[lo] as usize..self.bucket_start[hi] as usize {
                        let c = self.sorted_cell[k];
                        // Other cells hashed into these buckets are skipped, so no
                        // point is seen twice.
                        if c[0] != x || c[1] != y || c[2].wrapping_sub(z).unsigned_abs() > 1 {
                            continue;
                        }
                        let q = self.point[k];
                        let (dx, dy, dz) = (q[0] - pi.x, q[1] - pi.y, q[2] - pi.z);
                        if dx * dx + dy * dy + dz * dz <= eps2 {
                            out[found] = self.order[k];
                            found += 1;
                        }
                    }
                };
                if b >= 1 && b < self.mask {
                    scan(b - 1, b + 2);
                } else {
                    for bb in [b.wrapping_sub(1) & self.mask, b, (b + 1) & self.mask] {
                        scan(bb, bb + 1);
                    }
                }
            }
        }
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Textbook O(n²) DBSCAN (Wikipedia pseudocode), same visiting order.
    fn brute(points: &[Point3<f64>], eps: f64, min_points: usize) -> (Vec<i32>, usize) {
        let n = points.len();
        let region = |i: usize| -> Vec<usize> {
            (0..n)
                .filter(|&q| (points[q] - points[i]).norm_squared() <= eps * eps)
                .collect()
        };
        let mut labels = vec![UNVISITED; n];
        let mut c = 0;
        for i in 0..n {
            if labels[i] != UNVISITED {
                continue;
            }
            let nb = region(i);
            if nb.len() < min_points {
                labels[i] = NOISE;
                continue;
            }
            labels[i] = c;
            let mut seeds: Vec<usize> = nb.into_iter().filter(|&q| q != i).collect();
            let mut k = 0;
            while k < seeds.len() {
                let q = seeds[k];
                k += 1;
                if labels[q] == NOISE {
                    labels[q] = c;
                }
                if labels[q] != UNVISITED {
                    continue;
                }
                labels[q] = c;
                let nq = region(q);
                if nq.len() >= min_points {
                    seeds.extend(nq);
                }
            }
            c += 1;
        }
        (labels, c as usize)
    }

    #[test]
    fn matches_brute_force_on_random_clouds() {
        let mut rng = ChaCha8Rng::seed_from_u64(26);
        let mut db = Dbscan::new(600);
        let mut total_clusters = 0;
        let mut total_noise = 0;
        for case in 0..60 {
            let n = rng.random_range(1..=600);
            let side: f64 = [0.1, 0.5, 1.0, 3.0][case % 4];
            let mut points: Vec<Point3<f64>> = Vec::with_capacity(n);
            // A mix of blobs and uniform background, some at negative
            // coordinates (cell index sign) and some duplicated.
            let blobs = rng.random_range(1..6);
            let centres: Vec<Point3<f64>> = (0..blobs)
                .map(|_| {
                    Point3::new(
                        rng.random_range(-side..side),
                        rng.random_range(-side..side),
                        rng.random_range(-side..side),
                    )
                })
                .collect();
            for k in 0..n {
                let p = if rng.random_bool(0.6) {
                    let c = centres[k % blobs];
                    c + nalgebra::Vector3::new(
                        rng.random_range(-0.05..0.05),
                        rng.random_range(-0.05..0.05),
                        rng.random_range(-0.05..0.05),
                    )
                } else if k > 0 && rng.random_bool(0.05) {
                    points[rng.random_range(0..k)]
                } else {
                    Point3::new(
                        rng.random_range(-side..side),
                        rng.random_range(-side..side),
                        rng.random_range(-side..side),
                    )
                };
                points.push(p);
            }
            let eps = [0.01, 0.03, 0.08, 0.2][(case / 4) % 4];
            let min_points = [1, 2, 4, 8, 15][case % 5];
            let mut labels = vec![0; n];
            let k = db.run(&points, eps, min_points, &mut labels);
            let (expected, ek) = brute(&points, eps, min_points);
            assert_eq!(k, ek, "case {case}: n {n} eps {eps} min {min_points}");
            assert_eq!(
                labels, expected,
                "case {case}: n {n} eps {eps} min {min_points}"
            );
            total_clusters += k;
            total_noise += labels.iter().filter(|&&l| l == NOISE).count();
        }
        // The cases exercised both clusters and noise.
        assert!(
            total_clusters > 100 && total_noise > 100,
            "{total_clusters} {total_noise}"
        );
    }

    #[test]
    fn hand_made_line() {
        // 1-D chain along x: 0, 0.1, 0.2 (cluster), 0.5 (noise), 0.9, 1.0 (cluster with min 2).
        let pts: Vec<Point3<f64>> = [0.0, 0.1, 0.2, 0.5, 0.9, 1.0]
            .iter()
            .map(|&x| Point3::new(x, 0.0, 0.0))
            .collect();
        let mut db = Dbscan::new(6);
        let mut labels = [0; 6];
        assert_eq!(db.run(&pts, 0.1 + 1e-12, 2, &mut labels), 2);
        assert_eq!(labels, [0, 0, 0, NOISE, 1, 1]);
        // min 3: 0.0 and 0.2 have 2 neighbours (border), 0.1 has 3 (core).
        assert_eq!(db.run(&pts, 0.1 + 1e-12, 3, &mut labels), 1);
        assert_eq!(labels, [0, 0, 0, NOISE, NOISE, NOISE]);
        // Invalid eps: all noise.
        assert_eq!(db.run(&pts, f64::NAN, 1, &mut labels), 0);
        assert_eq!(labels, [NOISE; 6]);
        assert_eq!(db.run(&pts[..0], 0.1, 1, &mut labels[..0]), 0);
    }

    #[test]
    fn border_point_joins_first_cluster() {
        // Cores x = 0 and x = 2 (4 neighbours each with min 4) share border point x = 1 (3).
        let xs = [0.0, -0.5, -0.6, 1.0, 2.0, 2.5, 2.6];
        let pts: Vec<Point3<f64>> = xs.iter().map(|&x| Point3::new(x, 0.0, 0.0)).collect();
        let mut labels = [0; 7];
        let k = Dbscan::new(7).run(&pts, 1.0, 4, &mut labels);
        assert_eq!(k, 2);
        assert_eq!(labels, [0, 0, 0, 0, 1, 1, 1]);
    }
}
