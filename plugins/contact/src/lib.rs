//! Contact-force minimisation from tactile skin (paper Section III-A, eq. 2, 5–7).
//!
//! Gradient form: `v = γ_c H_cᵀ (a ∘ f)`, where row j of `H_c` is `n_jᵀ J_cj`
//! (the contact normal — the direction of the force on the robot — times the
//! position Jacobian at the contact centroid) and `a_j` is the activation of
//! contact j, an increasing bell of its force between `activation.on` and
//! `activation.full`. Moving along `v` decreases `V_c = Σ f_j²` (eq. 5). The
//! composer then projects every lower-priority task out of the active rows of
//! `H_c`, so no lower task can push into a contact.

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Output, Setup, Shape, Task, TaskError, activation, linalg, validate};

/// `params` of a `contact` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// γ_c, joint velocity per (skin unit × metre).
    pub gain: f64,
    /// Activation by a contact's resultant force (skin units): `on`, `full`.
    pub activation: activation::Rising,
    /// Most contacts handled per cycle (output rows).
    #[serde(default = "default_max_contacts")]
    pub max_contacts: usize,
}

fn default_max_contacts() -> usize {
    16
}

/// The contact task.
pub struct Contact {
    params: Params,
    jac: Vec<f64>,
}

impl Task for Contact {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        params.activation.validate()?;
        validate::at_least_one("max_contacts", params.max_contacts)?;
        Ok(Contact {
            jac: vec![0.0; 3 * setup.dof],
            params,
        })
    }

    fn shape(&self) -> Shape {
        Shape::gradient(self.params.max_contacts)
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let n = ctx.dof();
        let contacts = ctx.contacts();
        // Strongest contacts first would need sorting; the skin yields few
        // contacts, so keep the first max_contacts in perception order.
        let rows = contacts.len().min(self.params.max_contacts);
        out.set_rows(rows);
        out.gradient().fill(0.0);
        let mut v_c = 0.0;
        for (j, c) in contacts.iter().take(rows).enumerate() {
            ctx.point_jacobian(c.link as usize, c.point, &mut self.jac)?;
            let a = self.params.activation.at(c.force);
            let scale = self.params.gain * a * c.force;
            linalg::direction_row(c.normal, &self.jac, out.jacobian_row(j));
            for col in 0..n {
                let h = out.jacobian_row(j)[col];
                out.gradient()[col] += scale * h;
            }
            out.activation()[j] = a;
            v_c += c.force * c.force;
        }
        out.set_residual(v_c);
        Ok(())
    }
}

priostack_sdk::export_task!(Contact, name = "contact");
