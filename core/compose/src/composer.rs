//! The [`Composer`]: the recursion of the crate documentation, on buffers
//! sized once, allocation-free per cycle.

use crate::pinv::RowSvd;
use crate::{ComposeError, ComposerConfig, Form, Level, LevelStats, ProjectorMode};

/// Strict-priority composer. All buffers are allocated in [`Composer::new`]; `begin`/`add`
/// allocate nothing.
#[derive(Clone, Debug)]
pub struct Composer {
    dof: usize,
    max_rows: usize,
    config: ComposerConfig,
    qdot: Vec<f64>,
    /// Current projector, `dof × dof` row-major.
    p: Vec<f64>,
    p_next: Vec<f64>,
    /// `X = J P`, `max_rows × dof`.
    x: Vec<f64>,
    /// `A^{1/2} X`, fed to the SVD.
    xt: Vec<f64>,
    svd: RowSvd,
    /// SVO weights `1/(σ² + p(σ))`.
    w: Vec<f64>,
    /// `a^{3/2}` per row.
    a32: Vec<f64>,
    t: Vec<f64>,
    s: Vec<f64>,
    /// Rows `c_i = w_i (Q A^{3/2} X)_i`.
    c: Vec<f64>,
    /// Rows `d_i = P b_i`.
    d: Vec<f64>,
    dq: Vec<f64>,
    sorted: Vec<f64>,
    /// The active rows of a partially active level: Jacobian, reference, activation.
    cj: Vec<f64>,
    cr: Vec<f64>,
    ca: Vec<f64>,
}

impl Composer {
    /// A composer for `dof` joints and levels of up to `max_rows` rows.
    ///
    /// `config` is used as given; check user-supplied values with
    /// [`ComposerConfig::validate`] first.
    pub fn new(dof: usize, max_rows: usize, config: ComposerConfig) -> Composer {
        let mut c = Composer {
            dof,
            max_rows,
            config,
            qdot: vec![0.0; dof],
            p: vec![0.0; dof * dof],
            p_next: vec![0.0; dof * dof],
            x: vec![0.0; max_rows * dof],
            xt: vec![0.0; max_rows * dof],
            svd: RowSvd::new(max_rows, dof),
            w: vec![0.0; max_rows],
            a32: vec![0.0; max_rows],
            t: vec![0.0; max_rows],
            s: vec![0.0; max_rows],
            c: vec![0.0; max_rows * dof],
            d: vec![0.0; max_rows * dof],
            dq: vec![0.0; dof],
            sorted: vec![0.0; max_rows],
            cj: vec![0.0; max_rows * dof],
            cr: vec![0.0; max_rows],
            ca: vec![0.0; max_rows],
        };
        c.begin();
        c
    }

    /// Joints.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Largest level this composer accepts.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }

    /// The configuration in use.
    pub fn config(&self) -> &ComposerConfig {
        &self.config
    }

    /// Starts a cycle: `q̇ = 0`, `P = I`.
    pub fn begin(&mut self) {
        self.qdot.fill(0.0);
        set_identity(&mut self.p, self.dof);
    }

    /// The composed joint velocity so far.
    pub fn qdot(&self) -> &[f64] {
        &self.qdot
    }

    /// The current projector (`dof × dof`, row-major).
    pub fn projector(&self) -> &[f64] {
        &self.p
    }

    /// Adds the next level in priority order. Allocation-free. On error nothing changes.
    pub fn add(&mut self, level: &Level<'_>) -> Result<LevelStats, ComposeError> {
        level.validate(self.dof, self.max_rows)?;
        let (rows, n) = (level.rows, self.dof);
        // Rows with activation 0 are zero rows of A^{1/2}X and zero columns of
        // A^{3/2}: the Jacobi SVD never rotates them and they add exact zeros
        // everywhere, so dropping them gives the same q̇ and P bit for bit and
        // makes an inactive level (the joint-limit task far from the limits,
        // an obstacle beyond d̄) nearly free.
        if level.activation.iter().all(|&a| a > 0.0) {
            return self.add_active(level, level.jacobian, level.reference, level.activation);
        }
        let (mut cj, mut cr, mut ca) = (
            std::mem::take(&mut self.cj),
            std::mem::take(&mut self.cr),
            std::mem::take(&mut self.ca),
        );
        let mut m = 0;
        for i in 0..rows {
            if level.activation[i] > 0.0 {
                cj[m * n..(m + 1) * n].copy_from_slice(&level.jacobian[i * n..(i + 1) * n]);
                if level.form == Form::Reference {
                    cr[m] = level.reference[i];
                }
                ca[m] = level.activation[i];
                m += 1;
            }
        }
        let reference = if level.form == Form::Reference {
            &cr[..m]
        } else {
            &cr[..0]
        };
        let result = self.add_active(level, &cj[..m * n], reference, &ca[..m]);
        (self.cj, self.cr, self.ca) = (cj, cr, ca);
        let mut stats = result?;
        // The dropped rows have singular value 0.
        if m < rows.min(n) {
            stats.min_singular = 0.0;
        }
        Ok(stats)
    }

    /// [`Composer::add`] on the level's active rows `jac`, `reference`, `act`.
    fn add_active(
        &mut self,
        level: &Level<'_>,
        jac: &[f64],
        reference: &[f64],
        act: &[f64],
    ) -> Result<LevelStats, ComposeError> {
        let (m, n) = (act.len(), self.dof);
        let svo = self.config.svo();

        // X = J P and A^{1/2} X.
        for i in 0..m {
            let ji = &jac[i * n..(i + 1) * n];
            let xi = &mut self.x[i * n..(i + 1) * n];
            xi.fill(0.0);
            for (l, &jl) in ji.iter().enumerate() {
                if jl != 0.0 {
                    let pl = &self.p[l * n..(l + 1) * n];
                    for (x, p) in xi.iter_mut().zip(pl) {
                        *x += jl * p;
                    }
                }
            }
            let sa = act[i].sqrt();
            self.a32[i] = act[i] * sa;
            for (t, x) in self.xt[i * n..(i + 1) * n].iter_mut().zip(xi.iter()) {
                *t = sa * x;
            }
        }
        self.svd.compute(&self.xt[..m * n], m, n);
        let sigma = self.svd.sigma();
        for (w, &s) in self.w.iter_mut().zip(sigma) {
            *w = svo.weight(s);
        }
        let b = self.svd.b();
        let q = self.svd.q();

        // d_i = P b_i
        for i in 0..m {
            let bi = &b[i * n..(i + 1) * n];
            for k in 0..n {
                let pk = &self.p[k * n..(k + 1) * n];
                self.d[i * n + k] = pk.iter().zip(bi).map(|(p, x)| p * x).sum();
            }
        }

        // Contribution to q̇.
        match level.form {
            Form::Gradient => {
                for k in 0..n {
                    let pk = &self.p[k * n..(k + 1) * n];
                    self.dq[k] = pk.iter().zip(level.gradient).map(|(p, v)| p * v).sum();
                }
            }
            Form::Reference => {
                for i in 0..m {
                    let ji = &jac[i * n..(i + 1) * n];
                    let jq: f64 = ji.iter().zip(&self.qdot).map(|(j, q)| j * q).sum();
                    self.t[i] = self.a32[i] * (reference[i] - jq);
                }
                for i in 0..m {
                    let qi = &q[i * m..(i + 1) * m];
                    let s: f64 = qi.iter().zip(&self.t[..m]).map(|(a, b)| a * b).sum();
                    self.s[i] = s * self.w[i];
                }
                self.dq.fill(0.0);
                for i in 0..m {
                    let di = &self.d[i * n..(i + 1) * n];
                    for (o, x) in self.dq.iter_mut().zip(di) {
                        *o += self.s[i] * x;
                    }
                }
            }
        }
        if self.dq.iter().any(|v| !v.is_finite()) {
            return Err(ComposeError::NonFiniteResult);
        }

        // c_i = w_i Σ_j Q_ij a_j^{3/2} x_j   (= w_i b_i when A = I)
        for i in 0..m {
            let ci = &mut self.c[i * n..(i + 1) * n];
            ci.fill(0.0);
            for j in 0..m {
                let f = q[i * m + j] * self.a32[j];
                if f != 0.0 {
                    for (c, x) in ci.iter_mut().zip(&self.x[j * n..(j + 1) * n]) {
                        *c += f * x;
                    }
                }
            }
            let wi = self.w[i];
            for c in ci.iter_mut() {
                *c *= wi;
            }
        }

        // Projector update: Σ_i d_i c_iᵀ = P X^⊕ X, Σ_i b_i c_iᵀ = X^⊕ X.
        let left = match self.config.projector {
            ProjectorMode::Recursive => {
                self.p_next.copy_from_slice(&self.p);
                &self.d[..m * n]
            }
            ProjectorMode::Paper => {
                set_identity(&mut self.p_next, n);
                b
            }
        };
        for i in 0..m {
            let li = &left[i * n..(i + 1) * n];
            let ci = &self.c[i * n..(i + 1) * n];
            for (r, &lr) in li.iter().enumerate() {
                if lr != 0.0 {
                    for (p, c) in self.p_next[r * n..(r + 1) * n].iter_mut().zip(ci) {
                        *p -= lr * c;
                    }
                }
            }
        }
        if self.p_next.iter().any(|v| !v.is_finite()) {
            return Err(ComposeError::NonFiniteResult);
        }

        // Commit.
        for (q, d) in self.qdot.iter_mut().zip(&self.dq) {
            *q += d;
        }
        core::mem::swap(&mut self.p, &mut self.p_next);

        // Stats.
        let sorted = &mut self.sorted[..m];
        sorted.copy_from_slice(self.svd.sigma());
        sorted.sort_unstable_by(|x, y| y.total_cmp(x));
        let min_singular = if m == 0 {
            0.0
        } else {
            sorted[m.min(n).max(1) - 1]
        };
        let rank = sorted
            .iter()
            .filter(|&&s| s >= self.config.sigma_threshold && s > 0.0)
            .count();
        let residual = match level.form {
            Form::Gradient => 0.0,
            Form::Reference => (0..m)
                .map(|i| {
                    let ji = &jac[i * n..(i + 1) * n];
                    let jq: f64 = ji.iter().zip(&self.qdot).map(|(j, q)| j * q).sum();
                    let e = act[i] * (reference[i] - jq);
                    e * e
                })
                .sum::<f64>()
                .sqrt(),
        };
        Ok(LevelStats {
            rank,
            min_singular,
            residual,
        })
    }
}

fn set_identity(p: &mut [f64], n: usize) {
    p.fill(0.0);
    for i in 0..n {
        p[i * n + i] = 1.0;
    }
}
