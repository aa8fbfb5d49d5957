//! Obstacle avoidance from proximity sensing (paper Section III-C, eq. 4, 12–19).
//!
//! Reference form: one row per obstacle cluster i, `H_d,i = n_d,iᵀ J_p,i` (the
//! unit distance direction times the position Jacobian of the closest sensor)
//! with reference `−γ_d d_i` (eq. 17), so `ḋ_i = γ_d d_i > 0`: the sensor moves
//! away from the obstacle. Each row's activation is a decreasing bell of the
//! distance between `activation.full` and `activation.off` (the paper's d̄), so
//! the task fades in as an obstacle comes closer than d̄.

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Output, Setup, Shape, Task, TaskError, activation, linalg, validate};

/// `params` of an `obstacle` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// γ_d, 1/s.
    pub gain: f64,
    /// Activation by the obstacle's distance, metres: `full`, `off` (d̄).
    pub activation: activation::Falling,
    /// Most obstacles handled per cycle (output rows).
    #[serde(default = "default_max_obstacles")]
    pub max_obstacles: usize,
}

fn default_max_obstacles() -> usize {
    8
}

/// The obstacle avoidance task.
pub struct Obstacle {
    params: Params,
    jac: Vec<f64>,
}

impl Task for Obstacle {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        params.activation.validate()?;
        validate::at_least_one("max_obstacles", params.max_obstacles)?;
        Ok(Obstacle {
            jac: vec![0.0; 3 * setup.dof],
            params,
        })
    }

    fn shape(&self) -> Shape {
        Shape::reference(self.params.max_obstacles)
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let obstacles = ctx.obstacles();
        let mut rows = 0;
        let mut closest = f64::INFINITY;
        for o in obstacles {
            if rows == self.params.max_obstacles {
                break;
            }
            let d = (o.distance[0].powi(2) + o.distance[1].powi(2) + o.distance[2].powi(2)).sqrt();
            if !(d.is_finite() && d > 1e-9) {
                // A cluster centred on the sensor has no direction: skip it.
                continue;
            }
            closest = closest.min(d);
            let nd = [o.distance[0] / d, o.distance[1] / d, o.distance[2] / d];
            ctx.point_jacobian(o.sensor_link as usize, o.sensor_position, &mut self.jac)?;
            linalg::direction_row(nd, &self.jac, out.jacobian_row(rows));
            out.reference()[rows] = -self.params.gain * d;
            out.activation()[rows] = self.params.activation.at(d);
            rows += 1;
        }
        out.set_rows(rows);
        out.set_residual(closest);
        Ok(())
    }
}

priostack_sdk::export_task!(Obstacle, name = "obstacle");
