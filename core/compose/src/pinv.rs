//! Allocation-free SVD and regularised pseudo-inverse of small row-major matrices.
//!
//! The composer needs the SVD of an `m × n` task matrix every cycle (m = task rows, n = DoF,
//! both small). nalgebra's dynamic decompositions allocate, so this is a one-sided (Hestenes)
//! Jacobi SVD that works on buffers sized once in [`RowSvd::new`].
//!
//! One-sided Jacobi rotates pairs of *rows* of `A` until all rows are mutually orthogonal:
//! `B = Q A` with `Q` orthogonal (`m × m`) and the rows `b_i` of `B` orthogonal. Then
//! `A = Qᵀ B = Σ_i σ_i u_i v_iᵀ` with `σ_i = ‖b_i‖`, `u_i` = row `i` of `Q`, `v_i = b_i / σ_i`.
//! It needs no `m × m` Gram matrix (so it keeps the relative accuracy of small singular
//! values) and handles `m > n` (the surplus rows converge to zero).
//!
//! The regularised pseudo-inverse uses singular-value-oriented regularisation (SVO, Simetti &
//! Casalino): `σ⁺ = σ / (σ² + p(σ))`, `p(σ) = λ·Dec(0, σ_thr, σ)`, so directions with
//! `σ ≥ σ_thr` are inverted exactly and `σ⁺ → 0` continuously as `σ → 0`. Writing
//! `σ⁺ = σ·w(σ)` with `w = 1/(σ² + p)` gives `A^⊕ t = Σ_i b_i w_i (Q t)_i` — no division by
//! a small `σ` anywhere.

use crate::activation::dec;

/// Singular-value-oriented regularisation parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Svo {
    /// λ: the regularisation added to `σ²` at `σ = 0`.
    pub damping: f64,
    /// σ_thr: singular values at or above it are inverted without damping.
    pub threshold: f64,
}

impl Svo {
    /// `w(σ) = 1/(σ² + λ·Dec(0, σ_thr, σ))`, so that `σ⁺ = σ·w(σ)`.
    ///
    /// With `λ = 0` this is the truncated pseudo-inverse: directions with `σ < σ_thr` (or
    /// `σ = 0`) are dropped. That is bounded but not continuous; use `λ > 0` for smooth control.
    #[inline]
    pub fn weight(&self, sigma: f64) -> f64 {
        if self.damping > 0.0 {
            let d = sigma * sigma + self.damping * dec(0.0, self.threshold, sigma);
            if d > 0.0 { 1.0 / d } else { 0.0 }
        } else if sigma > 0.0 && sigma >= self.threshold {
            1.0 / (sigma * sigma)
        } else {
            0.0
        }
    }

    /// The regularised inverse singular value `σ⁺ = σ / (σ² + p(σ))`.
    #[inline]
    pub fn inverse(&self, sigma: f64) -> f64 {
        sigma * self.weight(sigma)
    }
}

/// Hard cap on Jacobi sweeps; quadratic convergence makes 6–10 typical for the sizes used.
const MAX_SWEEPS: usize = 60;

/// One-sided Jacobi SVD of a row-major `rows × cols` matrix in preallocated buffers.
#[derive(Clone, Debug)]
pub struct RowSvd {
    max_rows: usize,
    max_cols: usize,
    rows: usize,
    cols: usize,
    /// `B = Q A`, rows orthogonal, stride `cols`.
    b: Vec<f64>,
    /// `Q`, `rows × rows`, stride `rows`.
    q: Vec<f64>,
    sigma: Vec<f64>,
    sweeps: usize,
}

impl RowSvd {
    /// Workspace for matrices up to `max_rows × max_cols`.
    pub fn new(max_rows: usize, max_cols: usize) -> RowSvd {
        RowSvd {
            max_rows,
            max_cols,
            rows: 0,
            cols: 0,
            b: vec![0.0; max_rows * max_cols],
            q: vec![0.0; max_rows * max_rows],
            sigma: vec![0.0; max_rows],
            sweeps: 0,
        }
    }

    /// Factorises `a` (`rows × cols`, row-major, stride `cols`). Allocation-free.
    ///
    /// # Panics
    /// If the size exceeds the workspace or `a.len() != rows * cols` (caller bugs; the
    /// composer validates user input before calling this).
    pub fn compute(&mut self, a: &[f64], rows: usize, cols: usize) {
        assert!(
            rows <= self.max_rows && cols <= self.max_cols,
            "RowSvd: {rows}×{cols} exceeds workspace {}×{}",
            self.max_rows,
            self.max_cols
        );
        assert_eq!(a.len(), rows * cols, "RowSvd: input length");
        self.rows = rows;
        self.cols = cols;
        self.b[..rows * cols].copy_from_slice(a);
        let q = &mut self.q[..rows * rows];
        q.fill(0.0);
        for i in 0..rows {
            q[i * rows + i] = 1.0;
        }
        let tol = (cols.max(1) as f64).sqrt() * f64::EPSILON;
        let b = &mut self.b[..rows * cols];
        let mut sweeps = 0;
        while sweeps < MAX_SWEEPS {
            sweeps += 1;
            let mut rotated = false;
            for i in 0..rows {
                for j in (i + 1)..rows {
                    let (head, tail) = b.split_at_mut(j * cols);
                    let bi = &mut head[i * cols..(i + 1) * cols];
                    let bj = &mut tail[..cols];
                    let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
                    for (x, y) in bi.iter().zip(bj.iter()) {
                        alpha += x * x;
                        beta += y * y;
                        gamma += x * y;
                    }
                    if alpha == 0.0
                        || beta == 0.0
                        || gamma.abs() <= tol * alpha.sqrt() * beta.sqrt()
                    {
                        continue;
                    }
                    rotated = true;
                    // Rotation that zeroes the inner product of rows i and j.
                    let zeta = (beta - alpha) / (2.0 * gamma);
                    let t = zeta.signum() / (zeta.abs() + zeta.hypot(1.0));
                    let c = 1.0 / t.hypot(1.0);
                    let s = c * t;
                    for (x, y) in bi.iter_mut().zip(bj.iter_mut()) {
                        let (xi, yj) = (*x, *y);
                        *x = c * xi - s * yj;
                        *y = s * xi + c * yj;
                    }
                    let (qh, qt) = q.split_at_mut(j * rows);
                    let qi = &mut qh[i * rows..(i + 1) * rows];
                    let qj = &mut qt[..rows];
                    for (x, y) in qi.iter_mut().zip(qj.iter_mut()) {
                        let (xi, yj) = (*x, *y);
                        *x = c * xi - s * yj;
                        *y = s * xi + c * yj;
                    }
                }
            }
            if !rotated {
                break;
            }
        }
        self.sweeps = sweeps;
        for i in 0..rows {
            let bi = &b[i * cols..(i + 1) * cols];
            self.sigma[i] = bi.iter().map(|x| x * x).sum::<f64>().sqrt();
        }
    }

    /// Rows of the last factorised matrix.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns of the last factorised matrix.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Singular values, one per row, unsorted (`σ_i = ‖b_i‖`; with `rows > cols` the surplus
    /// are ≈ 0).
    pub fn sigma(&self) -> &[f64] {
        &self.sigma[..self.rows]
    }

    /// `B = Q A` (`rows × cols`), orthogonal rows `b_i = σ_i v_iᵀ`.
    pub fn b(&self) -> &[f64] {
        &self.b[..self.rows * self.cols]
    }

    /// `Q` (`rows × rows`, orthogonal); row `i` is the left singular vector `u_i`.
    pub fn q(&self) -> &[f64] {
        &self.q[..self.rows * self.rows]
    }

    /// Jacobi sweeps used by the last [`compute`](Self::compute) (including the final check).
    pub fn sweeps(&self) -> usize {
        self.sweeps
    }

    /// `out = A^⊕ t` with SVO regularisation. `scratch` needs `rows` entries, `out` `cols`.
    ///
    /// # Panics
    /// On wrong slice lengths.
    pub fn pinv_apply(&self, svo: Svo, t: &[f64], scratch: &mut [f64], out: &mut [f64]) {
        let (m, n) = (self.rows, self.cols);
        assert!(
            t.len() == m && scratch.len() >= m && out.len() == n,
            "pinv_apply: lengths"
        );
        let q = self.q();
        for i in 0..m {
            let qi = &q[i * m..(i + 1) * m];
            let s: f64 = qi.iter().zip(t).map(|(a, b)| a * b).sum();
            scratch[i] = s * svo.weight(self.sigma[i]);
        }
        out.fill(0.0);
        let b = self.b();
        for i in 0..m {
            let bi = &b[i * n..(i + 1) * n];
            for (o, x) in out.iter_mut().zip(bi) {
                *o += scratch[i] * x;
            }
        }
    }

    /// `out = A^⊕` (`cols × rows`, row-major) with SVO regularisation.
    ///
    /// # Panics
    /// On a wrong output length.
    pub fn pinv_matrix(&self, svo: Svo, out: &mut [f64]) {
        let (m, n) = (self.rows, self.cols);
        assert_eq!(out.len(), n * m, "pinv_matrix: output length");
        out.fill(0.0);
        let (b, q) = (self.b(), self.q());
        for i in 0..m {
            let w = svo.weight(self.sigma[i]);
            for k in 0..n {
                let bk = b[i * n + k] * w;
                for j in 0..m {
                    out[k * m + j] += bk * q[i * m + j];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::activation::inc;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    fn random(rng: &mut ChaCha8Rng, m: usize, n: usize) -> Vec<f64> {
        (0..m * n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    fn reconstruct(svd: &RowSvd) -> Vec<f64> {
        // A = Qᵀ B
        let (m, n) = (svd.rows(), svd.cols());
        let mut a = vec![0.0; m * n];
        for r in 0..m {
            for k in 0..n {
                a[r * n + k] = (0..m)
                    .map(|i| svd.q()[i * m + r] * svd.b()[i * n + k])
                    .sum();
            }
        }
        a
    }

    fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn bells_hit_their_end_values_and_midpoint() {
        assert_eq!(dec(0.0, 1.0, -1.0), 1.0);
        assert_eq!(dec(0.0, 1.0, 2.0), 0.0);
        assert!((dec(0.0, 1.0, 0.5) - 0.5).abs() < 1e-15);
        assert!((dec(0.0, 2.0, 0.5) - (0.5 * (PI / 4.0).cos() + 0.5)).abs() < 1e-15);
        assert!((inc(1.0, 3.0, 1.5) + dec(1.0, 3.0, 1.5) - 1.0).abs() < 1e-15);
        assert!(dec(0.0, 1.0, f64::NAN).is_nan());
    }

    #[test]
    fn svo_exact_above_threshold_and_vanishing_at_zero() {
        let svo = Svo {
            damping: 0.01,
            threshold: 0.05,
        };
        assert!((svo.inverse(0.5) - 2.0).abs() < 1e-15);
        assert!((svo.inverse(0.05) - 20.0).abs() < 1e-12);
        assert_eq!(svo.inverse(0.0), 0.0);
        assert!((svo.inverse(1e-6) - 1e-6 / (1e-12 + 0.01 * dec(0.0, 0.05, 1e-6))).abs() < 1e-15);
        assert!((svo.inverse(1e-6) - 1e-4).abs() < 1e-9);
        // bounded everywhere: sup σ⁺ is close to 1/σ_thr for this λ
        let sup = (0..=100_000)
            .map(|k| svo.inverse(k as f64 * 1e-6))
            .fold(0.0, f64::max);
        assert!(sup < 1.1 / 0.05 && sup > 1.0 / 0.05, "sup σ⁺ = {sup}");
        let trunc = Svo {
            damping: 0.0,
            threshold: 0.1,
        };
        assert_eq!(trunc.inverse(0.05), 0.0);
        assert!((trunc.inverse(0.2) - 5.0).abs() < 1e-15);
    }

    #[test]
    fn singular_values_match_nalgebra_and_reconstruct() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut svd = RowSvd::new(12, 12);
        for _ in 0..200 {
            let m = rng.random_range(1..=12);
            let n = rng.random_range(1..=12);
            let a = random(&mut rng, m, n);
            svd.compute(&a, m, n);
            let rec = reconstruct(&svd);
            assert!(
                max_abs_diff(&rec, &a) < 1e-13 * (m * n) as f64,
                "reconstruction {m}×{n}"
            );
            // rows of B orthogonal
            for i in 0..m {
                for j in (i + 1)..m {
                    let d: f64 = (0..n)
                        .map(|k| svd.b()[i * n + k] * svd.b()[j * n + k])
                        .sum();
                    assert!(d.abs() <= 1e-13 * (1.0 + svd.sigma()[i] * svd.sigma()[j]));
                }
            }
            let mut ours: Vec<f64> = svd.sigma().to_vec();
            ours.sort_by(|x, y| y.total_cmp(x));
            let mut theirs: Vec<f64> = DMatrix::from_row_slice(m, n, &a)
                .singular_values()
                .iter()
                .copied()
                .collect();
            theirs.sort_by(|x, y| y.total_cmp(x));
            for (k, s) in theirs.iter().enumerate() {
                assert!((ours[k] - s).abs() < 1e-12, "σ_{k}: {} vs {s}", ours[k]);
            }
            for s in &ours[theirs.len()..] {
                assert!(s.abs() < 1e-12, "surplus σ {s}");
            }
            assert!(svd.sweeps() < MAX_SWEEPS);
        }
    }

    #[test]
    fn pseudo_inverse_is_a_generalised_inverse_on_full_rank() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        // tiny threshold so random full-rank matrices are inverted exactly
        let svo = Svo {
            damping: 1e-10,
            threshold: 1e-6,
        };
        let mut svd = RowSvd::new(10, 10);
        for _ in 0..200 {
            let m = rng.random_range(1..=10);
            let n = rng.random_range(1..=10);
            let a = random(&mut rng, m, n);
            let am = DMatrix::from_row_slice(m, n, &a);
            if am.singular_values().min() < 1e-3 {
                continue;
            }
            svd.compute(&a, m, n);
            let mut pinv = vec![0.0; n * m];
            svd.pinv_matrix(svo, &mut pinv);
            let pm = DMatrix::from_row_slice(n, m, &pinv);
            let apa = &am * &pm * &am;
            let pap = &pm * &am * &pm;
            let scale = pm.norm().max(1.0);
            assert!((&apa - &am).amax() < 1e-11 * scale, "A A# A = A");
            assert!((&pap - &pm).amax() < 1e-11 * scale * scale, "A# A A# = A#");
            let reference = am.clone().pseudo_inverse(1e-12).expect("pinv");
            assert!((&pm - &reference).amax() < 1e-10 * scale * scale);
            // pinv_apply agrees with the matrix
            let t = random(&mut rng, m, 1);
            let mut out = vec![0.0; n];
            let mut scratch = vec![0.0; m];
            svd.pinv_apply(svo, &t, &mut scratch, &mut out);
            let expect = &pm * DMatrix::from_column_slice(m, 1, &t);
            assert!(max_abs_diff(&out, expect.as_slice()) < 1e-12 * scale);
        }
    }

    #[test]
    fn rank_deficient_input_gives_bounded_regularised_inverse() {
        // two identical rows plus a tiny perturbation: σ_min ≈ 1e-12
        let a = [1.0, 2.0, 3.0, 1.0, 2.0, 3.0 + 1e-12, 0.0, 1.0, 0.0];
        let mut svd = RowSvd::new(3, 3);
        svd.compute(&a, 3, 3);
        let svo = Svo {
            damping: 0.01,
            threshold: 0.05,
        };
        let mut pinv = vec![0.0; 9];
        svd.pinv_matrix(svo, &mut pinv);
        let norm = DMatrix::from_row_slice(3, 3, &pinv).singular_values().max();
        assert!(norm <= 1.1 / 0.05, "‖A^⊕‖ = {norm}");
        let mut s = svd.sigma().to_vec();
        s.sort_by(f64::total_cmp);
        assert!(s[0] < 1e-11);
    }

    #[test]
    fn zero_matrix_and_empty() {
        let mut svd = RowSvd::new(3, 4);
        svd.compute(&[0.0; 12], 3, 4);
        assert!(svd.sigma().iter().all(|&s| s == 0.0));
        let mut out = [1.0; 4];
        let mut scratch = [0.0; 3];
        svd.pinv_apply(
            Svo {
                damping: 0.01,
                threshold: 0.05,
            },
            &[1.0; 3],
            &mut scratch,
            &mut out,
        );
        assert_eq!(out, [0.0; 4]);
        svd.compute(&[], 0, 4);
        assert!(svd.sigma().is_empty());
    }
}
