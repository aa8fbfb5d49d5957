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
//! docs/ARCHITECTURE.md: eq. 6, 11 and 19 of the paper for its three tasks. `X^⊕` is a continuous (in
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
//! Joint limits: [`limits`] has the top-priority joint-limit task, [`saturator`] the final
//! [`Saturator`] and [`presets`] the Franka Panda's tables.

pub mod activation;
pub mod limits;
pub mod pinv;
pub mod presets;
pub mod saturator;

pub use activation::{dec, inc};
pub use limits::{JointLimitsConfig, LimitsConfigError, joint_limit_level};
pub use pinv::{RowSvd, Svo};
pub use presets::{franka_panda_jerk_max, franka_panda_limits};
pub use saturator::{SaturateError, SaturationReport, Saturator};

/// How a level's output enters `q̇`: a task-space reference `ẋ` (`rows`
/// entries) composed through the pseudo-inverse, or a joint-space vector `v`
/// (`dof` entries) added after projection (paper eq. 6). The ABI's enum, so
/// plugins, host and composer share one definition.
pub use priostack_abi::Form;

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
    /// A level of `form` whose `values` are its reference (`rows` entries)
    /// or its gradient (`dof` entries).
    pub fn new(
        form: Form,
        rows: usize,
        jacobian: &'a [f64],
        values: &'a [f64],
        activation: &'a [f64],
    ) -> Level<'a> {
        let (reference, gradient) = match form {
            Form::Reference => (values, &[][..]),
            Form::Gradient => (&[][..], values),
        };
        Level {
            form,
            rows,
            jacobian,
            reference,
            gradient,
            activation,
        }
    }

    /// A reference-form level.
    pub fn reference(
        rows: usize,
        jacobian: &'a [f64],
        xdot: &'a [f64],
        activation: &'a [f64],
    ) -> Self {
        Level::new(Form::Reference, rows, jacobian, xdot, activation)
    }

    /// A gradient-form level.
    pub fn gradient(rows: usize, jacobian: &'a [f64], v: &'a [f64], activation: &'a [f64]) -> Self {
        Level::new(Form::Gradient, rows, jacobian, v, activation)
    }
}

impl Level<'_> {
    /// Checks the level against `dof` joints and `max_rows`: lengths, finite
    /// values, activations in `[0, 1]`. The one check both the composer and
    /// the runtime (for a plugin's output) apply.
    pub fn validate(&self, dof: usize, max_rows: usize) -> Result<(), ComposeError> {
        let (m, n) = (self.rows, dof);
        if m > max_rows {
            return Err(ComposeError::TooManyRows { rows: m, max_rows });
        }
        check_len("jacobian", self.jacobian.len(), m * n)?;
        check_len("activation", self.activation.len(), m)?;
        match self.form {
            Form::Reference => check_len("reference", self.reference.len(), m)?,
            Form::Gradient => check_len("gradient", self.gradient.len(), n)?,
        }
        if let Some(k) = self.jacobian.iter().position(|v| !v.is_finite()) {
            return Err(ComposeError::NonFiniteJacobian {
                row: k / n,
                col: k % n,
                value: self.jacobian[k],
            });
        }
        match self.form {
            Form::Reference => check_finite("reference", self.reference)?,
            Form::Gradient => check_finite("gradient", self.gradient)?,
        }
        check_finite("activation", self.activation)?;
        if let Some(k) = self
            .activation
            .iter()
            .position(|a| !(0.0..=1.0).contains(a))
        {
            return Err(ComposeError::ActivationOutOfRange {
                index: k,
                value: self.activation[k],
            });
        }
        Ok(())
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
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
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

mod composer;
pub use composer::Composer;

#[cfg(test)]
mod tests;
