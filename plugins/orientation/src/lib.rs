//! End-effector orientation: hold a link's orientation at a target.
//!
//! Reference form, three rows: `J = J_ω` (the angular-velocity Jacobian of the
//! link, base frame) and `ω* = γ e`, where `e = θ u` is the rotation vector of
//! `R* Rᵀ` (the rotation still to make, base frame). The target is `rpy`
//! (roll, pitch, yaw, R = Rz·Ry·Rx) or, when absent, the orientation the link
//! has on the first cycle after creation or `reset`.
//!
//! The ABI serves position Jacobians of points; `J_ω` follows from those of
//! the link origin `o` and of `o + e_x`, `o + e_y`: for a rigid body
//! `v(o + r) − v(o) = ω × r`, so `ω × e_x = (0, ω_z, −ω_y)` and
//! `ω × e_y = (−ω_z, 0, ω_x)`.

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Output, Setup, Shape, Task, TaskError, validate};

/// `params` of an `orientation` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// γ, 1/s.
    pub gain: f64,
    /// Target roll, pitch, yaw in the base frame, rad (default: hold the first orientation).
    #[serde(default)]
    pub rpy: Option<[f64; 3]>,
    /// Controlled link (default: the stack's tip).
    #[serde(default)]
    pub link: Option<String>,
}

/// Row-major 3×3 rotation.
pub type Mat3 = [f64; 9];

/// `Rz(yaw) · Ry(pitch) · Rx(roll)`, row-major.
pub fn rpy_matrix(rpy: [f64; 3]) -> Mat3 {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    [
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    ]
}

/// Rotation vector `θ u` of `a · bᵀ` (the rotation taking `b` to `a`).
pub fn rotation_error(a: &Mat3, b: &Mat3) -> [f64; 3] {
    // m = a bᵀ
    let mut m = [0.0; 9];
    for r in 0..3 {
        for c in 0..3 {
            m[3 * r + c] = (0..3).map(|k| a[3 * r + k] * b[3 * c + k]).sum();
        }
    }
    let cos = ((m[0] + m[4] + m[8] - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = cos.acos();
    let v = [
        0.5 * (m[7] - m[5]),
        0.5 * (m[2] - m[6]),
        0.5 * (m[3] - m[1]),
    ];
    let s = theta.sin();
    if theta < 1e-6 {
        return v;
    }
    if s > 1e-6 {
        let k = theta / s;
        return v.map(|x| x * k);
    }
    // θ ≈ π: m ≈ 2uuᵀ − I; take the largest diagonal for u's magnitude and
    // the skew part (or the off-diagonals) for the signs.
    let d = [m[0], m[4], m[8]];
    let i = (0..3).fold(0, |best, k| if d[k] > d[best] { k } else { best });
    let mut u = [0.0; 3];
    u[i] = ((d[i] + 1.0) * 0.5).max(0.0).sqrt();
    for k in 0..3 {
        if k != i {
            u[k] = (m[3 * i + k] + m[3 * k + i]) / (4.0 * u[i]);
        }
    }
    let norm = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    u.map(|x| x / norm * theta)
}

/// The orientation task.
pub struct Orientation {
    gain: f64,
    link: usize,
    fixed_target: Option<Mat3>,
    target: Option<Mat3>,
    jac: [Vec<f64>; 3],
}

impl Task for Orientation {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        let link = match &params.link {
            None => setup.tip_link,
            Some(name) => setup.link(name).ok_or_else(|| {
                TaskError::msg(format!(
                    "link: unknown link `{name}` (links: {})",
                    setup.link_names.join(", ")
                ))
            })?,
        };
        if let Some(rpy) = params.rpy
            && !rpy.iter().all(|v| v.is_finite())
        {
            return Err(TaskError::new("rpy must be finite"));
        }
        let fixed_target = params.rpy.map(rpy_matrix);
        let n = setup.dof;
        Ok(Orientation {
            gain: params.gain,
            link,
            fixed_target,
            target: fixed_target,
            jac: [vec![0.0; 3 * n], vec![0.0; 3 * n], vec![0.0; 3 * n]],
        })
    }

    fn shape(&self) -> Shape {
        Shape::reference(3)
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let n = ctx.dof();
        let Some(f) = ctx.frames().get(self.link) else {
            return Err(TaskError::new("orientation: the host sent too few frames"));
        };
        let r = f.rotation;
        let target = *self.target.get_or_insert(r);
        let o = f.position;
        let [j0, jx, jy] = &mut self.jac;
        ctx.point_jacobian(self.link, o, j0)?;
        ctx.point_jacobian(self.link, [o[0] + 1.0, o[1], o[2]], jx)?;
        ctx.point_jacobian(self.link, [o[0], o[1] + 1.0, o[2]], jy)?;
        // Row k of a 3×n Jacobian starts at k·n.
        for c in 0..n {
            // ω_x = (ω × e_y)_z, ω_y = −(ω × e_x)_z, ω_z = (ω × e_x)_y.
            out.jacobian_row(0)[c] = jy[2 * n + c] - j0[2 * n + c];
            out.jacobian_row(1)[c] = -(jx[2 * n + c] - j0[2 * n + c]);
            out.jacobian_row(2)[c] = jx[n + c] - j0[n + c];
        }
        let e = rotation_error(&target, &r);
        for (reference, ek) in out.reference()[..3].iter_mut().zip(e) {
            *reference = self.gain * ek;
        }
        out.activation()[..3].fill(1.0);
        out.set_rows(3);
        out.set_residual((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt());
        Ok(())
    }

    fn reset(&mut self) -> Result<(), TaskError> {
        self.target = self.fixed_target;
        Ok(())
    }
}

priostack_sdk::export_task!(Orientation, name = "orientation");
