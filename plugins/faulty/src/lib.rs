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

/// `params` of a `faulty` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// Which fault to inject.
    pub fault: String,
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

const FAULTS: &[&str] = &[
    "none",
    "panic",
    "nan",
    "inf_jacobian",
    "too_many_rows",
    "error",
    "stall",
    "panic_in_new",
    "alloc",
];

impl Task for Faulty {
    type Params = Params;

    fn new(params: Params, _setup: &Setup) -> Result<Self, TaskError> {
        if !FAULTS.contains(&params.fault.as_str()) {
            return Err(TaskError::msg(format!(
                "unknown fault `{}` (one of {})",
                params.fault,
                FAULTS.join(", ")
            )));
        }
        if params.fault == "panic_in_new" {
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
        match self.params.fault.as_str() {
            "panic" => panic!("faulty: injected panic at cycle {}", ctx.cycle()),
            "nan" => {
                out.reference()[0] = f64::NAN;
                out.gradient()[0] = f64::NAN;
            }
            "inf_jacobian" => out.jacobian_row(0)[0] = f64::INFINITY,
            "too_many_rows" => {
                // Bypass set_rows' clamp the way a buggy C plugin could.
                out.set_rows(usize::MAX);
                return Err(TaskError::new("faulty: claimed more rows than its shape"));
            }
            "error" => return Err(TaskError::new("faulty: injected error")),
            "alloc" => drop(std::hint::black_box(vec![0u8; 64])),
            "stall" => std::thread::sleep(std::time::Duration::from_millis(self.params.stall_ms)),
            _ => {}
        }
        Ok(())
    }
}

priostack_sdk::export_task!(Faulty, name = "faulty", version = env!("CARGO_PKG_VERSION"));
