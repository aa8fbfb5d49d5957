//! A task that misbehaves on purpose, for fault-injection tests.
//!
//! It behaves like a one-row, well-formed task (row `e_0ᵀ`, reference 0)
//! until cycle `after`, then injects the configured `fault`:
//! `panic` (panics in update), `nan` (NaN reference), `inf_jacobian`,
//! `too_many_rows` (claims more rows than its shape), `error` (returns an
//! error status), `stall` (sleeps `stall_ms` in update), `panic_in_new`, `alloc` (allocates
//! in update, for the conformance testkit's allocation check).

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Form, Output, Setup, Shape, Task, TaskError};

/// The fault a `faulty` task injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(crate = "priostack_sdk::serde", rename_all = "snake_case")]
pub enum Fault {
    /// A well-formed task throughout.
    None,
    /// Panics in update.
    Panic,
    /// NaN reference and gradient.
    Nan,
    /// An infinite Jacobian entry.
    InfJacobian,
    /// Claims more rows than its shape, then returns an error.
    TooManyRows,
    /// Returns an error status.
    Error,
    /// Sleeps `stall_ms` in update.
    Stall,
    /// Panics in `new`.
    PanicInNew,
    /// Allocates in update.
    Alloc,
}

/// `params` of a `faulty` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// Which fault to inject.
    pub fault: Fault,
    /// Cycle (counted by this task) from which the fault is injected.
    #[serde(default)]
    pub after: u64,
    /// Stall duration for `stall`.
    #[serde(default)]
    pub stall_ms: u64,
    /// Form to report (`reference` or `gradient`).
    #[serde(default)]
    pub gradient: bool,
}

/// The faulty task.
pub struct Faulty {
    params: Params,
    cycles: u64,
}

impl Task for Faulty {
    type Params = Params;

    fn new(params: Params, _setup: &Setup) -> Result<Self, TaskError> {
        if params.fault == Fault::PanicInNew {
            panic!("faulty: injected panic in new");
        }
        Ok(Faulty { params, cycles: 0 })
    }

    fn shape(&self) -> Shape {
        Shape {
            max_rows: 1,
            form: if self.params.gradient {
                Form::Gradient
            } else {
                Form::Reference
            },
        }
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let active = self.cycles >= self.params.after;
        self.cycles += 1;
        out.set_rows(1);
        out.jacobian_row(0).fill(0.0);
        out.jacobian_row(0)[0] = 1.0;
        out.reference()[0] = 0.0;
        out.gradient().fill(0.0);
        out.activation()[0] = 1.0;
        if !active {
            return Ok(());
        }
        match self.params.fault {
            Fault::Panic => panic!("faulty: injected panic at cycle {}", ctx.cycle()),
            Fault::Nan => {
                out.reference()[0] = f64::NAN;
                out.gradient()[0] = f64::NAN;
            }
            Fault::InfJacobian => out.jacobian_row(0)[0] = f64::INFINITY,
            Fault::TooManyRows => {
                // Bypass set_rows' clamp the way a buggy C plugin could.
                out.set_rows(usize::MAX);
                return Err(TaskError::new("faulty: claimed more rows than its shape"));
            }
            Fault::Error => return Err(TaskError::new("faulty: injected error")),
            Fault::Alloc => drop(std::hint::black_box(vec![0u8; 64])),
            Fault::Stall => {
                std::thread::sleep(std::time::Duration::from_millis(self.params.stall_ms))
            }
            Fault::None | Fault::PanicInNew => {}
        }
        Ok(())
    }
}

priostack_sdk::export_task!(Faulty, name = "faulty");
