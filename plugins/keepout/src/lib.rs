//! Keep links out of a half-space: for example an elbow above a table, or a
//! forearm behind a wall plane.
//!
//! The plane is given by a point `p₀` and a unit normal `n` pointing to the
//! allowed side; the signed distance of a control point `x` (a link origin
//! plus an optional offset in the link frame) is `d = nᵀ (x − p₀)`.
//! Reference form, one row per control point: `J = nᵀ J_p(x)` and
//! `ḋ = γ (off − d)` while `d < off`, with activation `Dec(full, off, d)`:
//! full at or below `full` (which may be negative: already through the plane),
//! fading to 0 at `off`. So the point is pushed back to `off` from the plane
//! and the row vanishes smoothly once it is there.

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Output, Setup, Shape, Task, TaskError, activation, linalg, validate};

/// A control point: a link origin plus an offset in the link frame.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Point {
    /// Link name.
    pub link: String,
    /// Offset in the link frame, metres.
    #[serde(default)]
    pub offset: [f64; 3],
}

/// The plane.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Plane {
    /// A point of the plane, base frame, metres.
    pub point: [f64; 3],
    /// Normal towards the allowed side (normalised on load).
    pub normal: [f64; 3],
}

/// `params` of a `keepout` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// γ, 1/s.
    pub gain: f64,
    /// The plane.
    pub plane: Plane,
    /// Control points kept on the allowed side.
    pub points: Vec<Point>,
    /// Activation by the signed distance, metres (`full` may be negative: inside the plane).
    pub activation: activation::Falling,
}

/// The keep-out task.
pub struct Keepout {
    gain: f64,
    activation: activation::Falling,
    p0: [f64; 3],
    normal: [f64; 3],
    points: Vec<(usize, [f64; 3])>,
    jac: Vec<f64>,
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Task for Keepout {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        let a = params.activation;
        if !(a.full.is_finite() && a.off.is_finite() && a.full < a.off) {
            return Err(TaskError::msg(format!(
                "activation needs full < off, got full = {}, off = {}",
                a.full, a.off
            )));
        }
        validate::at_least_one("points", params.points.len())?;
        let nn = dot(params.plane.normal, params.plane.normal).sqrt();
        if !(nn.is_finite() && nn > 1e-9 && params.plane.point.iter().all(|v| v.is_finite())) {
            return Err(TaskError::new(
                "plane needs a finite point and a non-zero normal",
            ));
        }
        let normal = params.plane.normal.map(|v| v / nn);
        let mut points = Vec::with_capacity(params.points.len());
        for p in &params.points {
            let Some(link) = setup.link(&p.link) else {
                return Err(TaskError::msg(format!(
                    "points: unknown link `{}` (links: {})",
                    p.link,
                    setup.link_names.join(", ")
                )));
            };
            if !p.offset.iter().all(|v| v.is_finite()) {
                return Err(TaskError::msg(format!(
                    "points: offset of `{}` is not finite",
                    p.link
                )));
            }
            points.push((link, p.offset));
        }
        Ok(Keepout {
            gain: params.gain,
            activation: a,
            p0: params.plane.point,
            normal,
            points,
            jac: vec![0.0; 3 * setup.dof],
        })
    }

    fn shape(&self) -> Shape {
        Shape::reference(self.points.len())
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let frames = ctx.frames();
        let mut closest = f64::INFINITY;
        for (row, &(link, off)) in self.points.iter().enumerate() {
            let Some(f) = frames.get(link) else {
                return Err(TaskError::new("keepout: the host sent too few frames"));
            };
            let r = &f.rotation;
            let x = [
                f.position[0] + r[0] * off[0] + r[1] * off[1] + r[2] * off[2],
                f.position[1] + r[3] * off[0] + r[4] * off[1] + r[5] * off[2],
                f.position[2] + r[6] * off[0] + r[7] * off[1] + r[8] * off[2],
            ];
            let d = dot(
                self.normal,
                [x[0] - self.p0[0], x[1] - self.p0[1], x[2] - self.p0[2]],
            );
            closest = closest.min(d);
            ctx.point_jacobian(link, x, &mut self.jac)?;
            linalg::direction_row(self.normal, &self.jac, out.jacobian_row(row));
            out.reference()[row] = self.gain * (self.activation.off - d).max(0.0);
            out.activation()[row] = self.activation.at(d);
        }
        out.set_rows(self.points.len());
        out.set_residual(closest);
        Ok(())
    }
}

priostack_sdk::export_task!(Keepout, name = "keepout");
