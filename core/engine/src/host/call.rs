//! The host's side of one `update` call into a plugin: link frames in ABI
//! form, the Jacobian service the plugin may call back, the output buffers
//! it writes (each followed by guard words), the context it reads, and the
//! check of what it wrote.
//!
//! The runtime ([`crate::cycle`]) and the plugin testkit (`core/testkit`)
//! both use this module, so a plugin is conformance-tested against the very
//! code that runs it.

use crate::compose::{ComposeError, Form, Level};
use crate::robot::{Kinematics, RobotModel};
use priostack_abi::{
    PS_ERR, PS_OK, PsContact, PsContext, PsFrame, PsInput, PsMatrixMut, PsObstacle, PsSlice,
    PsStatus, PsTaskOutput,
};
use std::ffi::c_void;

/// Words written after each output buffer; a plugin that writes past what it
/// was lent changes them, which [`OutputBuffers::guards_intact`] detects
/// before any value is used.
pub const GUARD_WORDS: usize = 4;

/// The guard value: a signalling NaN with a payload no arithmetic produces.
pub const GUARD: f64 = f64::from_bits(0x7ff4_dead_beef_0bad);

/// What was wrong with a plugin's output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputFault {
    /// `rows > max_rows`.
    TooManyRows,
    /// NaN or infinity in the Jacobian.
    NonFiniteJacobian,
    /// NaN or infinity in the reference or gradient.
    NonFiniteReference,
    /// Activation outside [0, 1] or not finite.
    BadActivation,
    /// The plugin wrote past the end of an output buffer (a guard word changed).
    Overflow,
}

/// base ← link frames of `kin` in ABI form (`out[l]` for link `l`).
pub fn copy_frames(kin: &Kinematics, out: &mut [PsFrame]) {
    for (dst, iso) in out.iter_mut().zip(kin.frames()) {
        let t = iso.translation.vector;
        let r = iso.rotation.to_rotation_matrix();
        let m = r.matrix();
        dst.position = [t.x, t.y, t.z];
        for i in 0..3 {
            for j in 0..3 {
                dst.rotation[3 * i + j] = m[(i, j)];
            }
        }
    }
}

/// The Jacobian service of one call: this cycle's model and frames.
pub struct JacobianService<'a> {
    model: &'a RobotModel,
    kin: &'a Kinematics,
    refuse: bool,
}

impl<'a> JacobianService<'a> {
    /// Serves point Jacobians of `kin`'s frames.
    pub fn new(model: &'a RobotModel, kin: &'a Kinematics) -> Self {
        Self {
            model,
            kin,
            refuse: false,
        }
    }

    /// A service that refuses every request (for testing how a plugin copes).
    pub fn refusing(model: &'a RobotModel, kin: &'a Kinematics) -> Self {
        Self {
            refuse: true,
            ..Self::new(model, kin)
        }
    }
}

unsafe extern "C" fn jacobian_service(
    host: *const c_void,
    link: u32,
    point: *const f64,
    out: PsMatrixMut,
) -> PsStatus {
    if host.is_null() || point.is_null() || out.ptr.is_null() {
        return PS_ERR;
    }
    // SAFETY: `host` is the JacobianService the context was built with,
    // alive for the call (CallContext borrows it); `point` has 3 values
    // (ABI contract).
    let (h, p) = unsafe {
        (
            &*host.cast::<JacobianService<'_>>(),
            [*point, *point.add(1), *point.add(2)],
        )
    };
    let n = h.model.dof();
    let link = link as usize;
    if h.refuse
        || link >= h.model.link_names().len()
        || out.rows < 3
        || out.cols != n
        || !p.iter().all(|v| v.is_finite())
    {
        return PS_ERR;
    }
    let len = 2 * out.row_stride + n.saturating_sub(1) * out.col_stride + 1;
    // SAFETY: the plugin promises `out` covers 3 × n elements with its strides.
    let buf = unsafe { std::slice::from_raw_parts_mut(out.ptr, len) };
    h.kin.point_jacobian(
        h.model,
        link,
        &nalgebra::Vector3::new(p[0], p[1], p[2]),
        buf,
        out.row_stride,
        out.col_stride,
    );
    PS_OK
}

/// Everything one `update` call reads, borrowed for the call.
pub struct CallContext<'a> {
    /// Controller time, s.
    pub time: f64,
    /// Cycle period, s.
    pub dt: f64,
    /// Cycle counter.
    pub cycle: u64,
    /// Joint positions.
    pub q: &'a [f64],
    /// Joint velocities (the last command).
    pub qd: &'a [f64],
    /// Link frames, ABI form.
    pub frames: &'a [PsFrame],
    /// The Jacobian service.
    pub jacobian: &'a JacobianService<'a>,
    /// Contacts of the inputs the task uses.
    pub contacts: &'a [PsContact],
    /// Obstacles of the inputs the task uses.
    pub obstacles: &'a [PsObstacle],
    /// The inputs the task uses.
    pub inputs: &'a [PsInput],
}

impl CallContext<'_> {
    /// The ABI view. Valid as long as `self` and what it borrows.
    pub fn to_abi(&self) -> PsContext {
        PsContext {
            struct_size: std::mem::size_of::<PsContext>(),
            time: self.time,
            dt: self.dt,
            cycle: self.cycle,
            q: PsSlice {
                ptr: self.q.as_ptr(),
                len: self.q.len(),
            },
            qd: PsSlice {
                ptr: self.qd.as_ptr(),
                len: self.qd.len(),
            },
            frames: self.frames.as_ptr(),
            links: self.frames.len(),
            jacobian: Some(jacobian_service),
            host: (self.jacobian as *const JacobianService<'_>).cast(),
            contacts: self.contacts.as_ptr(),
            n_contacts: self.contacts.len(),
            obstacles: self.obstacles.as_ptr(),
            n_obstacles: self.obstacles.len(),
            inputs: self.inputs.as_ptr(),
            n_inputs: self.inputs.len(),
        }
    }
}

/// The output buffers of one task instance, sized from its shape, each
/// followed by [`GUARD_WORDS`] guard words.
#[derive(Clone, Debug)]
pub struct OutputBuffers {
    max_rows: usize,
    dof: usize,
    jacobian: Vec<f64>,
    reference: Vec<f64>,
    gradient: Vec<f64>,
    activation: Vec<f64>,
}

impl OutputBuffers {
    /// Buffers for up to `max_rows` rows of a `dof`-joint robot.
    pub fn new(max_rows: usize, dof: usize) -> OutputBuffers {
        let guarded = |len: usize| {
            let mut v = vec![0.0; len + GUARD_WORDS];
            v[len..].fill(GUARD);
            v
        };
        OutputBuffers {
            max_rows,
            dof,
            jacobian: guarded(max_rows * dof),
            reference: guarded(max_rows),
            gradient: guarded(dof),
            activation: guarded(max_rows),
        }
    }

    /// A fresh output view of these buffers (rows 0, flags 0), valid until
    /// `self` is moved or dropped.
    pub fn output(&mut self) -> PsTaskOutput {
        PsTaskOutput::over(
            self.max_rows,
            self.dof,
            self.jacobian.as_mut_ptr(),
            self.reference.as_mut_ptr(),
            self.gradient.as_mut_ptr(),
            self.activation.as_mut_ptr(),
        )
    }

    /// True when no guard word changed: the plugin wrote only inside the
    /// buffers it was lent.
    pub fn guards_intact(&self) -> bool {
        let (m, n) = (self.max_rows, self.dof);
        [
            &self.jacobian[m * n..],
            &self.reference[m..],
            &self.gradient[n..],
            &self.activation[m..],
        ]
        .iter()
        .all(|g| g.iter().all(|v| v.to_bits() == GUARD.to_bits()))
    }

    /// The first `rows` rows as a composer level of `form`.
    ///
    /// # Panics
    /// If `rows > max_rows`.
    pub fn level(&self, form: Form, rows: usize) -> Level<'_> {
        let values = match form {
            Form::Reference => &self.reference[..rows],
            Form::Gradient => &self.gradient[..self.dof],
        };
        Level::new(
            form,
            rows,
            &self.jacobian[..rows * self.dof],
            values,
            &self.activation[..rows],
        )
    }

    /// Checks what a plugin wrote into these buffers through `out`: its
    /// row count, the guard words, then every value the composer will read
    /// ([`Level::validate`], the composer's own check). Returns the rows.
    pub fn check(&self, out: &PsTaskOutput, form: Form) -> Result<usize, OutputFault> {
        if !self.guards_intact() {
            return Err(OutputFault::Overflow);
        }
        let rows = out.rows as usize;
        if rows > self.max_rows {
            return Err(OutputFault::TooManyRows);
        }
        self.level(form, rows)
            .validate(self.dof, self.max_rows)
            .map(|()| rows)
            .map_err(|e| match e {
                ComposeError::NonFiniteJacobian { .. } => OutputFault::NonFiniteJacobian,
                ComposeError::NonFinite {
                    field: "activation",
                    ..
                }
                | ComposeError::ActivationOutOfRange { .. } => OutputFault::BadActivation,
                ComposeError::NonFinite { .. } => OutputFault::NonFiniteReference,
                ComposeError::TooManyRows { .. }
                | ComposeError::Length { .. }
                | ComposeError::NonFiniteResult => OutputFault::TooManyRows,
            })
    }

    /// Bits of everything the host reads after an update with `rows` rows
    /// (for comparing two instances or two runs).
    pub fn fingerprint(&self, out: &PsTaskOutput) -> Vec<u64> {
        let (r, n) = ((out.rows as usize).min(self.max_rows), self.dof);
        let mut v = vec![r as u64, u64::from(out.flags), u64::from(out.phase)];
        v.push(out.residual.to_bits());
        v.extend(self.jacobian[..r * n].iter().map(|x| x.to_bits()));
        v.extend(self.reference[..r].iter().map(|x| x.to_bits()));
        v.extend(self.activation[..r].iter().map(|x| x.to_bits()));
        v.extend(self.gradient[..n].iter().map(|x| x.to_bits()));
        v
    }

    /// The Jacobian rows written (`rows × dof`, row-major).
    pub fn jacobian(&self, rows: usize) -> &[f64] {
        &self.jacobian[..rows * self.dof]
    }
    /// The reference entries written.
    pub fn reference(&self, rows: usize) -> &[f64] {
        &self.reference[..rows]
    }
    /// The gradient (`dof` entries).
    pub fn gradient(&self) -> &[f64] {
        &self.gradient[..self.dof]
    }
    /// The activations written.
    pub fn activation(&self, rows: usize) -> &[f64] {
        &self.activation[..rows]
    }
    /// Rows the buffers were sized for.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The four buffers of `o` with their lengths.
    fn buffers(o: &PsTaskOutput) -> [(*mut f64, usize); 4] {
        [
            (o.jacobian.ptr, o.jacobian.rows * o.jacobian.cols),
            (o.reference.ptr, o.reference.len),
            (o.gradient.ptr, o.gradient.len),
            (o.activation.ptr, o.activation.len),
        ]
    }

    #[test]
    fn a_write_past_any_buffer_is_caught_and_inside_is_not() {
        let mut b = OutputBuffers::new(2, 3);
        let out = b.output();
        for (ptr, len) in buffers(&out) {
            // SAFETY: the last element of each buffer.
            unsafe { *ptr.add(len - 1) = 1.0 };
        }
        assert!(b.guards_intact());
        for k in 0..4 {
            let mut c = b.clone();
            let o = c.output();
            let (ptr, len) = buffers(&o)[k];
            // SAFETY: the first guard word, inside the allocation.
            unsafe { *ptr.add(len) = 0.0 };
            assert!(!c.guards_intact(), "buffer {k}");
            assert_eq!(c.check(&o, Form::Reference), Err(OutputFault::Overflow));
        }
    }

    #[test]
    fn check_maps_each_bad_value_to_its_fault() {
        let mut b = OutputBuffers::new(2, 2);
        let mut out = b.output();
        out.rows = 1;
        // SAFETY: inside the buffers.
        unsafe { *out.activation.ptr = 1.0 };
        assert_eq!(b.check(&out, Form::Reference), Ok(1));
        out.rows = 3;
        assert_eq!(
            b.check(&out, Form::Reference),
            Err(OutputFault::TooManyRows)
        );
        let cases = [
            (0, Form::Reference, OutputFault::NonFiniteJacobian),
            (1, Form::Reference, OutputFault::NonFiniteReference),
            (2, Form::Gradient, OutputFault::NonFiniteReference),
            (3, Form::Reference, OutputFault::BadActivation),
        ];
        for (k, form, fault) in cases {
            let mut c = b.clone();
            let mut o = c.output();
            o.rows = 1;
            // SAFETY: the first element of buffer k.
            unsafe { *buffers(&o)[k].0 = f64::NAN };
            assert_eq!(c.check(&o, form), Err(fault), "buffer {k}");
        }
    }
}
