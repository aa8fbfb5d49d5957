//! Row-major small-matrix helpers plugins commonly need.

/// `out[c] = Σ_r w[r] · m[r][c]` for a row-major `rows × cols` matrix.
pub fn weighted_row_sum(m: &[f64], rows: usize, cols: usize, w: &[f64], out: &mut [f64]) {
    out[..cols].fill(0.0);
    for r in 0..rows {
        let row = &m[r * cols..(r + 1) * cols];
        for (o, v) in out[..cols].iter_mut().zip(row) {
            *o += w[r] * v;
        }
    }
}

/// Euclidean norm.
pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}
