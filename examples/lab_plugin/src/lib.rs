//! A lab's own task: keep the TCP in a vertical plane `x = x*` (for example
//! the plane of a conveyor), whatever the tasks below do.
//!
//! Reference form, one row: `J = e_xᵀ J_p(tip)`, `ẋ = γ (x* − x)`.

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Output, Setup, Shape, Task, TaskError, validate};

/// `params` of the task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// γ, 1/s.
    pub gain: f64,
    /// The plane's x, base frame, metres.
    pub x: f64,
}

/// The task.
pub struct TcpX {
    params: Params,
    tip: usize,
    jac: Vec<f64>,
}

impl Task for TcpX {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        if !params.x.is_finite() {
            return Err(TaskError::new("x must be finite"));
        }
        Ok(TcpX {
            params,
            tip: setup.tip_link,
            jac: vec![0.0; 3 * setup.dof],
        })
    }

    fn shape(&self) -> Shape {
        Shape::reference(1)
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let n = ctx.dof();
        let Some(p) = ctx.link_position(self.tip) else {
            return Err(TaskError::new("no tip frame"));
        };
        ctx.point_jacobian(self.tip, p, &mut self.jac)?;
        out.set_rows(1);
        out.jacobian_row(0).copy_from_slice(&self.jac[..n]);
        let e = self.params.x - p[0];
        out.reference()[0] = self.params.gain * e;
        out.activation()[0] = 1.0;
        out.set_residual(e.abs());
        Ok(())
    }
}

priostack_sdk::export_task!(TcpX, name = "lab_tcp_x");

#[cfg(test)]
mod tests {
    use super::*;
    use priostack_sdk::testing::{Harness, World, setup};

    #[test]
    fn pulls_the_tip_to_the_plane() {
        let mut h = Harness::<TcpX>::new("gain = 2.0\nx = 0.5", &setup(2, 3)).unwrap();
        let mut w = World::new(2, 3);
        w.frames[2].position = [0.4, 0.0, 0.3];
        w.jacobian = Box::new(|_, _, out| {
            out.copy_from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
            true
        });
        let out = h.update(&w).unwrap();
        assert_eq!(out.jacobian, vec![1.0, 2.0]);
        assert!((out.reference[0] - 0.2).abs() < 1e-12);
    }
}
