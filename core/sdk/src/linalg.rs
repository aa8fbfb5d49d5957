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

/// `out[c] = dᵀ J[:, c]`: the row of a 3 × `out.len()` row-major position
/// Jacobian `jac` along direction `d` (a contact normal, an obstacle
/// direction, a plane normal).
pub fn direction_row(d: [f64; 3], jac: &[f64], out: &mut [f64]) {
    let n = out.len();
    for (col, o) in out.iter_mut().enumerate() {
        *o = d[0] * jac[col] + d[1] * jac[n + col] + d[2] * jac[2 * n + col];
    }
}
