//! Strict-priority null-space composition of task outputs, and joint limits.
//!
//! This is where the null-space projection lives. Each cycle the [`Composer`] starts from
//! `q̇ = 0, P = I` ([`Composer::begin`]) and takes the tasks in priority order
//! ([`Composer::add`]). A task (a [`Level`]) gives `J (m × n)`, per-row activations
//! `a ∈ [0,1]`, and either a task-space reference `ẋ` ([`Form::Reference`]) or a joint-space
//! vector `v` ([`Form::Gradient`], the paper's eq. 6).
//!
//! # The formula
//!
//! Let `X = J P`, `A = diag(a)`, `X̃ = A^{1/2} X = Σ σ_i u_i v_iᵀ` (SVD), and the
//! activation-aware regularised pseudo-inverse
//!
//! ```text
//! X^⊕ = X̃^♯ A^{3/2},    X̃^♯ = Σ_i v_i σ_i/(σ_i² + p(σ_i)) u_iᵀ,    p(σ) = λ·Dec(0, σ_thr, σ)
//! ```
//!
//! (singular-value-oriented regularisation: directions with `σ ≥ σ_thr` are not damped). This
//! is exactly the iCAT operator of Simetti & Casalino, `(XᵀAX + V ᵀH V)^# XᵀA A`, with the
//! regulariser `VᵀHV` built on the singular values of `A^{1/2}X` (so that `σ_thr` is in the
//! units of `J`'s singular values and the usual SVO pseudo-inverse is recovered for `A = I`),
//! and without iCAT's extra `η(I−Q)ᵀ(I−Q)` term and `W` matrix (continuity already follows from
//! the SVO-regularised inverse being a continuous function of `X̃`). Then, per level:
//!
//! ```text
//! gradient form:   q̇ ← q̇ + P v
//! reference form:  q̇ ← q̇ + P X^⊕ (ẋ − J q̇)
//! Recursive:       P ← P (I − X^⊕ X)          (= P − (JP)^#(JP) for a=1, well-conditioned)
//! Paper:           P ← I − X^⊕ X              (= eq. 18, I − (JP)^#(JP), literally)
//! ```
//!
//! For fully active rows (`A = I`) and `σ_min(JP) ≥ σ_thr`, `X^⊕ = (JP)^#`, `P X^⊕ = X^⊕`
//! (P is then an orthogonal projector) and this is the exact strict-priority recursion of
//! DESIGN §5: eq. 6, 11 and 19 of the paper for its three tasks. `X^⊕` is a continuous (in
//! fact Lipschitz) function of `J`, `P` and `a`, so `q̇` and `P` are continuous through
//! activation ramps: a lone row with activation `a` contributes `a` times its full-activation
//! share while `√a·σ ≥ σ_thr`, and its contribution vanishes like `O(a)` as `a → 0`. Plain row
//! scaling of an undamped pseudo-inverse would instead jump at `a = 0⁺`
//! (`(aJ)^#(aẋ) = J^# ẋ` for every `a > 0`). The steepest part of a ramp is where a singular
//! value crosses the SVO band `[0, σ_thr]`: there `‖dq̇/da‖` is of order `‖ẋ − Jq̇‖/σ_thr`. The leading `P` in
//! the reference update is a no-op when `P` is an orthogonal projector and keeps a partially
//! active level from leaking into the row spaces of higher, fully active ones.
//!
//! `q̇` is bounded everywhere: `‖X̃^♯‖ ≤ sup_σ σ/(σ²+p(σ))` (≈ `1.03/σ_thr` with the defaults).
//!
//! The gradient form uses `v` as given: a joint-space vector cannot be attributed to rows, so
//! a gradient task that wants its `v` to fade must scale it itself (for the contact task,
//! `v = γ_c H_cᵀ f` fades with the forces). Its activations weight its rows in the projector
//! update, like any other level.
//!
//! # Difference from the paper
//!
//! Eq. 18 defines the third task's projector as `P_e = I − (J_e P_H)^# (J_e P_H)`, which
//! projects out the trajectory task but not the contact task: the obstacle task can disturb
//! `H_c q̇`. [`ProjectorMode::Recursive`] (the default) uses
//! `P_e = P_H − (J_e P_H)^# (J_e P_H)` so that every lower task leaves every higher one
//! untouched. [`ProjectorMode::Paper`] reproduces eq. 18 for comparison; in that mode each level
//! resets the projector to `I − X^⊕X`, forgetting all earlier levels.
//!
//! Joint limits: [`limits`] has the top-priority joint-limit task and the final [`Saturator`].

pub mod limits;
pub mod pinv;

pub use limits::{
    JointLimitsConfig, LimitsConfigError, SaturationReport, Saturator, franka_panda_jerk_max,
    franka_panda_limits, joint_limit_level,
};
pub use pinv::{RowSvd, Svo, dec, inc};

/// How a level's output enters `q̇`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// A task-space reference `ẋ` (`rows` entries), composed through the pseudo-inverse.
    Reference,
    /// A joint-space vector `v` (`dof` entries) added after projection (paper eq. 6).
    Gradient,
}

/// Which projector update follows each level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ProjectorMode {
    /// `P ← P (I − X^⊕X)`: every lower level leaves every higher one untouched.
    #[default]
    Recursive,
    /// `P ← I − X^⊕X`: the paper's eq. 18 literally (for comparisons).
    Paper,
}

/// Regularisation and projector choice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ComposerConfig {
    /// λ: SVO regularisation at `σ = 0` (units of σ², i.e. (m/rad)² for position tasks).
    /// Must be > 0 for a bounded and continuous `q̇`; 0 selects the truncated pseudo-inverse.
    pub damping: f64,
    /// σ_thr: singular values of `A^{1/2}JP` at or above it are not damped. Must be > 0.
    pub sigma_threshold: f64,
    /// Projector update rule.
    pub projector: ProjectorMode,
}

impl Default for ComposerConfig {
    /// `λ = 0.01`, `σ_thr = 0.05`, recursive projector.
    ///
    /// The Panda's position Jacobians have singular values of 0.1–1 m/rad away from
    /// singularities, so σ_thr = 0.05 leaves normal operation undamped. With `λ = 4σ_thr²`
    /// the regularised inverse peaks at ≈ 1.03/σ_thr ≈ 20.5 rad/m just below σ_thr and then
    /// decreases smoothly to 0: a 0.02 m/s task reference never asks for more than
    /// ≈ 0.41 rad/s through a singular direction.
    fn default() -> Self {
        ComposerConfig {
            damping: 0.01,
            sigma_threshold: 0.05,
            projector: ProjectorMode::Recursive,
        }
    }
}

impl ComposerConfig {
    /// Checks the values a user can put in a stack file.
    pub fn validate(&self) -> Result<(), ComposerConfigError> {
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err(ComposerConfigError::Damping(self.damping));
        }
        if !(self.sigma_threshold.is_finite() && self.sigma_threshold > 0.0) {
            return Err(ComposerConfigError::SigmaThreshold(self.sigma_threshold));
        }
        Ok(())
    }

    /// The SVO parameters of this configuration.
    pub fn svo(&self) -> Svo {
        Svo {
            damping: self.damping,
            threshold: self.sigma_threshold,
        }
    }
}

/// Invalid [`ComposerConfig`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ComposerConfigError {
    /// λ negative or not finite.
    #[error("composer damping (λ) must be finite and ≥ 0, found {0}")]
    Damping(f64),
    /// σ_thr not positive or not finite.
    #[error("composer sigma_threshold must be finite and > 0, found {0}")]
    SigmaThreshold(f64),
}

/// One task's output for the composer, borrowed from the task's buffers.
#[derive(Clone, Copy, Debug)]
pub struct Level<'a> {
    /// Reference or gradient form.
    pub form: Form,
    /// Task rows `m` (may be 0).
    pub rows: usize,
    /// `rows × dof`, row-major, row stride `dof`.
    pub jacobian: &'a [f64],
    /// `rows` entries: task-space reference `ẋ` (Reference form; ignored otherwise).
    pub reference: &'a [f64],
    /// `dof` entries: joint-space vector `v` (Gradient form; ignored otherwise).
    pub gradient: &'a [f64],
    /// `rows` entries in `[0, 1]`.
    pub activation: &'a [f64],
}

impl<'a> Level<'a> {
    /// A reference-form level.
    pub fn reference(
        rows: usize,
        jacobian: &'a [f64],
        reference: &'a [f64],
        activation: &'a [f64],
    ) -> Level<'a> {
        Level {
            form: Form::Reference,
            rows,
            jacobian,
            reference,
            gradient: &[],
            activation,
        }
    }

    /// A gradient-form level.
    pub fn gradient(
        rows: usize,
        jacobian: &'a [f64],
        gradient: &'a [f64],
        activation: &'a [f64],
    ) -> Level<'a> {
        Level {
            form: Form::Gradient,
            rows,
            jacobian,
            reference: &[],
            gradient,
            activation,
        }
    }
}

/// Per-level diagnostics (for monitoring).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LevelStats {
    /// Singular values of `A^{1/2} J P` that are ≥ σ_thr (directions solved without damping).
    pub rank: usize,
    /// Smallest of the `min(rows, dof)` singular values of `A^{1/2} J P` (0 for `rows = 0`).
    pub min_singular: f64,
    /// `‖A (ẋ − J q̇)‖` after this level; 0 for the gradient form.
    pub residual: f64,
}

/// Why a level was rejected. The composer's state is unchanged after an error.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ComposeError {
    /// More rows than the composer was sized for.
    #[error("level has {rows} rows but the composer was sized for at most {max_rows}")]
    TooManyRows {
        /// Rows given.
        rows: usize,
        /// `max_rows` passed to [`Composer::new`].
        max_rows: usize,
    },
    /// A slice has the wrong length.
    #[error("{field} has {found} entries, expected {expected}")]
    Length {
        /// Which input (`jacobian`, `reference`, `gradient`, `activation`, `q`, `qdot`).
        field: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        found: usize,
    },
    /// A Jacobian entry is NaN or infinite.
    #[error("jacobian[{row}, {col}] is not finite ({value})")]
    NonFiniteJacobian {
        /// Row.
        row: usize,
        /// Column (joint).
        col: usize,
        /// The value.
        value: f64,
    },
    /// A vector entry is NaN or infinite.
    #[error("{field}[{index}] is not finite ({value})")]
    NonFinite {
        /// Which input (`reference`, `gradient`, `activation`, `q`, `qdot`).
        field: &'static str,
        /// Index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// An activation outside `[0, 1]`.
    #[error("activation[{index}] = {value} is outside [0, 1]")]
    ActivationOutOfRange {
        /// Row.
        index: usize,
        /// The value.
        value: f64,
    },
    /// Finite but huge inputs overflowed; the level was not applied.
    #[error("the level's contribution overflowed to a non-finite q̇ or projector")]
    NonFiniteResult,
}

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

    fn validate(&self, level: &Level<'_>) -> Result<(), ComposeError> {
        let (m, n) = (level.rows, self.dof);
        if m > self.max_rows {
            return Err(ComposeError::TooManyRows {
                rows: m,
                max_rows: self.max_rows,
            });
        }
        check_len("jacobian", level.jacobian.len(), m * n)?;
        check_len("activation", level.activation.len(), m)?;
        match level.form {
            Form::Reference => check_len("reference", level.reference.len(), m)?,
            Form::Gradient => check_len("gradient", level.gradient.len(), n)?,
        }
        if let Some(k) = level.jacobian.iter().position(|v| !v.is_finite()) {
            return Err(ComposeError::NonFiniteJacobian {
                row: k / n,
                col: k % n,
                value: level.jacobian[k],
            });
        }
        match level.form {
            Form::Reference => check_finite("reference", level.reference)?,
            Form::Gradient => check_finite("gradient", level.gradient)?,
        }
        check_finite("activation", level.activation)?;
        if let Some(k) = level
            .activation
            .iter()
            .position(|a| !(0.0..=1.0).contains(a))
        {
            return Err(ComposeError::ActivationOutOfRange {
                index: k,
                value: level.activation[k],
            });
        }
        Ok(())
    }

    /// Adds the next level in priority order. Allocation-free. On error nothing changes.
    pub fn add(&mut self, level: &Level<'_>) -> Result<LevelStats, ComposeError> {
        self.validate(level)?;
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

fn check_len(field: &'static str, found: usize, expected: usize) -> Result<(), ComposeError> {
    if found == expected {
        Ok(())
    } else {
        Err(ComposeError::Length {
            field,
            expected,
            found,
        })
    }
}

fn check_finite(field: &'static str, v: &[f64]) -> Result<(), ComposeError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(ComposeError::NonFinite {
            field,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests;
