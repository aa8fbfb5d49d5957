//! Drive a [`Task`] in-process without the host, for plugin unit tests.
//!
//! [`World`] holds what the host would pass (time, q, frames, contacts,
//! obstacles and a Jacobian function); [`Harness`] owns output buffers of the
//! task's shape and calls `update` through the same safe wrappers the exported
//! shims use. (Loading the built library through the real host is the job of
//! the engine's tests and the conformance testkit.)

use crate::abi::{
    PS_ERR, PS_OK, PsContact, PsContext, PsFrame, PsMatrixMut, PsObstacle, PsSlice, PsStatus,
    PsTaskOutput,
};
use crate::{Context, Form, Output, Setup, Shape, Task, TaskError, parse_params};
use std::ffi::c_void;
use std::path::PathBuf;

/// Jacobian function of a [`World`]: `(link, point) -> 3 × dof row-major`.
pub type JacobianFn = Box<dyn Fn(usize, [f64; 3], &mut [f64]) -> bool>;

/// Everything a task can see on one cycle.
pub struct World {
    /// Time, s.
    pub time: f64,
    /// Period, s.
    pub dt: f64,
    /// Joint positions.
    pub q: Vec<f64>,
    /// Joint velocities.
    pub qd: Vec<f64>,
    /// Link frames.
    pub frames: Vec<PsFrame>,
    /// Contacts.
    pub contacts: Vec<PsContact>,
    /// Obstacles.
    pub obstacles: Vec<PsObstacle>,
    /// Jacobian service.
    pub jacobian: JacobianFn,
}

impl World {
    /// A world of `dof` joints and `links` frames at the origin, with a
    /// Jacobian that returns zeros.
    pub fn new(dof: usize, links: usize) -> World {
        World {
            time: 0.0,
            dt: 0.001,
            q: vec![0.0; dof],
            qd: vec![0.0; dof],
            frames: vec![
                PsFrame {
                    position: [0.0; 3],
                    rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
                };
                links
            ],
            contacts: Vec::new(),
            obstacles: Vec::new(),
            jacobian: Box::new(move |_, _, out| {
                out.fill(0.0);
                true
            }),
        }
    }
}

unsafe extern "C" fn world_jacobian(
    host: *const c_void,
    link: u32,
    point: *const f64,
    out: PsMatrixMut,
) -> PsStatus {
    // SAFETY: `host` is the &World passed by Harness::update for this call,
    // `point` has 3 values, `out` is a 3 × dof row-major buffer (Context checks).
    unsafe {
        let world = &*host.cast::<World>();
        let p = [*point, *point.add(1), *point.add(2)];
        let buf = std::slice::from_raw_parts_mut(out.ptr, out.rows * out.cols);
        if (world.jacobian)(link as usize, p, buf) {
            PS_OK
        } else {
            PS_ERR
        }
    }
}

/// The outputs of one update, copied out of the harness buffers.
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    /// Rows filled.
    pub rows: usize,
    /// Jacobian rows (`rows` × dof, row-major).
    pub jacobian: Vec<f64>,
    /// Reference (`rows`).
    pub reference: Vec<f64>,
    /// Gradient (`dof`).
    pub gradient: Vec<f64>,
    /// Activations (`rows`).
    pub activation: Vec<f64>,
    /// Residual.
    pub residual: f64,
    /// Phase.
    pub phase: u32,
    /// Flags.
    pub flags: u32,
}

/// A task plus host-like output buffers.
pub struct Harness<T: Task> {
    /// The task under test.
    pub task: T,
    /// Its shape.
    pub shape: Shape,
    dof: usize,
    jac: Vec<f64>,
    reference: Vec<f64>,
    gradient: Vec<f64>,
    activation: Vec<f64>,
}

/// A default [`Setup`] for tests: `dof` joints, `links` links named `l0..`,
/// tip = last link, limits ±π and 2 rad/s.
pub fn setup(dof: usize, links: usize) -> Setup {
    Setup {
        dof,
        link_names: (0..links).map(|i| format!("l{i}")).collect(),
        joint_names: (0..dof).map(|i| format!("j{i}")).collect(),
        tip_link: links.saturating_sub(1),
        q_min: vec![-std::f64::consts::PI; dof],
        q_max: vec![std::f64::consts::PI; dof],
        qd_max: vec![2.0; dof],
        rate_hz: 1000.0,
        task_name: "test".into(),
        stack_path: PathBuf::from("test.toml"),
        inputs: Vec::new(),
    }
}

impl<T: Task> Harness<T> {
    /// Create the task from a params table written as TOML (the body of
    /// `[task.params]`), exactly as the shim would.
    pub fn new(params_toml: &str, setup: &Setup) -> Result<Self, TaskError> {
        let text = format!(
            "[[task]]\nname = \"{}\"\n[task.params]\n{params_toml}\n",
            setup.task_name
        );
        let params: T::Params = parse_params(&text, &setup.stack_path, 0, &setup.task_name)?;
        let task = T::new(params, setup)?;
        let shape = task.shape();
        let (m, n) = (shape.max_rows, setup.dof);
        Ok(Harness {
            task,
            shape,
            dof: n,
            jac: vec![0.0; m * n],
            reference: vec![0.0; m],
            gradient: vec![0.0; n],
            activation: vec![0.0; m],
        })
    }

    /// Run one update against `world`.
    pub fn update(&mut self, world: &World) -> Result<Outputs, TaskError> {
        let (m, n) = (self.shape.max_rows, self.dof);
        let raw_ctx = PsContext {
            struct_size: std::mem::size_of::<PsContext>(),
            time: world.time,
            dt: world.dt,
            cycle: 0,
            q: PsSlice {
                ptr: world.q.as_ptr(),
                len: world.q.len(),
            },
            qd: PsSlice {
                ptr: world.qd.as_ptr(),
                len: world.qd.len(),
            },
            frames: world.frames.as_ptr(),
            links: world.frames.len(),
            jacobian: Some(world_jacobian),
            host: (world as *const World).cast(),
            contacts: world.contacts.as_ptr(),
            n_contacts: world.contacts.len(),
            obstacles: world.obstacles.as_ptr(),
            n_obstacles: world.obstacles.len(),
            inputs: std::ptr::null(),
            n_inputs: 0,
        };
        let mut raw_out = PsTaskOutput::over(
            m,
            n,
            self.jac.as_mut_ptr(),
            self.reference.as_mut_ptr(),
            self.gradient.as_mut_ptr(),
            self.activation.as_mut_ptr(),
        );
        {
            // SAFETY: every pointer above borrows live buffers of the stated sizes.
            let ctx = unsafe { Context::from_raw(&raw_ctx, n) };
            // SAFETY: the buffers have the task's shape and are borrowed mutably here only.
            let mut out = unsafe { Output::from_raw(&mut raw_out, m, n) };
            self.task.update(&ctx, &mut out)?;
        }
        let rows = raw_out.rows as usize;
        Ok(Outputs {
            rows,
            jacobian: self.jac[..rows * n].to_vec(),
            reference: self.reference[..rows].to_vec(),
            gradient: if self.shape.form == Form::Gradient {
                self.gradient.clone()
            } else {
                Vec::new()
            },
            activation: self.activation[..rows].to_vec(),
            residual: raw_out.residual,
            phase: raw_out.phase,
            flags: raw_out.flags,
        })
    }
}
