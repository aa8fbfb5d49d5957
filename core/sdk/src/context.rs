//! What a task sees each cycle ([`Context`]) and where it writes ([`Output`]):
//! safe views of the host's `PsContext` and `PsTaskOutput`.

use crate::TaskError;
use crate::abi::{self, PS_OK, PsContact, PsContext, PsFrame, PsInput, PsObstacle, PsTaskOutput};

/// The per-cycle view a task reads. Everything is borrowed from the host.
pub struct Context<'a> {
    raw: &'a PsContext,
    dof: usize,
}

impl<'a> Context<'a> {
    /// Wrap a raw context.
    ///
    /// # Safety
    /// Every pointer in `raw` must be valid for the lengths it states for `'a`
    /// (the host guarantees this for the duration of `update`).
    pub unsafe fn from_raw(raw: &'a PsContext, dof: usize) -> Self {
        Self { raw, dof }
    }

    /// Controller time, seconds.
    pub fn time(&self) -> f64 {
        self.raw.time
    }
    /// Cycle period, seconds.
    pub fn dt(&self) -> f64 {
        self.raw.dt
    }
    /// Cycle counter.
    pub fn cycle(&self) -> u64 {
        self.raw.cycle
    }
    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.dof
    }
    /// Joint positions.
    pub fn q(&self) -> &'a [f64] {
        // SAFETY: from_raw's contract.
        unsafe { slice(self.raw.q.ptr, self.raw.q.len) }
    }
    /// Joint velocities (the last command sent).
    pub fn qd(&self) -> &'a [f64] {
        // SAFETY: from_raw's contract.
        unsafe { slice(self.raw.qd.ptr, self.raw.qd.len) }
    }
    /// Link frames in the base frame.
    pub fn frames(&self) -> &'a [PsFrame] {
        // SAFETY: from_raw's contract.
        unsafe { slice(self.raw.frames, self.raw.links) }
    }
    /// Origin of a link in the base frame.
    pub fn link_position(&self, link: usize) -> Option<[f64; 3]> {
        self.frames().get(link).map(|f| f.position)
    }
    /// Contacts from the declared skin inputs.
    pub fn contacts(&self) -> &'a [PsContact] {
        // SAFETY: from_raw's contract.
        unsafe { slice(self.raw.contacts, self.raw.n_contacts) }
    }
    /// Obstacles from the declared proximity inputs.
    pub fn obstacles(&self) -> &'a [PsObstacle] {
        // SAFETY: from_raw's contract.
        unsafe { slice(self.raw.obstacles, self.raw.n_obstacles) }
    }
    /// Declared inputs with their latest raw bytes.
    pub fn inputs(&self) -> &'a [PsInput] {
        // SAFETY: from_raw's contract.
        unsafe { slice(self.raw.inputs, self.raw.n_inputs) }
    }
    /// Raw bytes of a declared input (the transport's sample, borrowed).
    pub fn input_bytes(&self, index: usize) -> Option<&'a [u8]> {
        self.inputs().get(index).map(|i| {
            // SAFETY: from_raw's contract covers input payloads.
            unsafe { slice(i.bytes.ptr, i.bytes.len) }
        })
    }

    /// Position Jacobian (3 × dof, row-major into `out`, `out.len() >= 3·dof`)
    /// of `point` (base frame) rigidly attached to `link`.
    pub fn point_jacobian(
        &self,
        link: usize,
        point: [f64; 3],
        out: &mut [f64],
    ) -> Result<(), TaskError> {
        if out.len() < 3 * self.dof {
            return Err(TaskError::new(
                "point_jacobian: output shorter than 3 x dof",
            ));
        }
        let Some(f) = self.raw.jacobian else {
            return Err(TaskError::new("host provides no Jacobian service"));
        };
        let view = abi::PsMatrixMut {
            ptr: out.as_mut_ptr(),
            rows: 3,
            cols: self.dof,
            row_stride: self.dof,
            col_stride: 1,
        };
        // SAFETY: the host's callback writes 3 x dof elements into `view`, which
        // covers `out` (checked above); `point` lives for the call.
        let status = unsafe { f(self.raw.host, link as u32, point.as_ptr(), view) };
        if status == PS_OK {
            Ok(())
        } else {
            Err(TaskError::new(
                "Jacobian service refused the request (bad link index?)",
            ))
        }
    }
}

/// The host-owned output buffers of one task.
pub struct Output<'a> {
    raw: &'a mut PsTaskOutput,
    max_rows: usize,
    dof: usize,
}

impl<'a> Output<'a> {
    /// Wrap raw output buffers.
    ///
    /// # Safety
    /// The buffers must have the sizes of the task's shape (`max_rows`, `dof`),
    /// be valid and unaliased for `'a`.
    pub unsafe fn from_raw(raw: &'a mut PsTaskOutput, max_rows: usize, dof: usize) -> Self {
        Self { raw, max_rows, dof }
    }
    /// Number of joints (Jacobian columns).
    pub fn dof(&self) -> usize {
        self.dof
    }
    /// Largest row count.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }
    /// Rows filled this cycle.
    pub fn rows(&self) -> usize {
        self.raw.rows as usize
    }
    /// Set the rows filled this cycle (clamped to `max_rows`).
    pub fn set_rows(&mut self, rows: usize) {
        self.raw.rows = rows.min(self.max_rows) as u32;
    }
    /// Row `r` of the Jacobian (`dof` entries). Panics if `r >= max_rows`.
    pub fn jacobian_row(&mut self, r: usize) -> &mut [f64] {
        assert!(r < self.max_rows, "row {r} out of range");
        let m = self.raw.jacobian;
        assert_eq!(m.col_stride, 1, "host Jacobian buffers are row-major");
        // SAFETY: r < max_rows and the host buffer is max_rows x dof row-major.
        unsafe { std::slice::from_raw_parts_mut(m.ptr.add(r * m.row_stride), self.dof) }
    }
    /// Task-space reference, `max_rows` entries.
    pub fn reference(&mut self) -> &mut [f64] {
        // SAFETY: from_raw's contract.
        unsafe { slice_mut(self.raw.reference.ptr, self.raw.reference.len) }
    }
    /// Joint-space vector (gradient form), `dof` entries.
    pub fn gradient(&mut self) -> &mut [f64] {
        // SAFETY: from_raw's contract.
        unsafe { slice_mut(self.raw.gradient.ptr, self.raw.gradient.len) }
    }
    /// Activation per row, `max_rows` entries.
    pub fn activation(&mut self) -> &mut [f64] {
        // SAFETY: from_raw's contract.
        unsafe { slice_mut(self.raw.activation.ptr, self.raw.activation.len) }
    }
    /// Monitoring scalar (for example ‖e‖).
    pub fn set_residual(&mut self, r: f64) {
        self.raw.residual = r;
    }
    /// Monitoring phase (for example the waypoint index).
    pub fn set_phase(&mut self, phase: u32) {
        self.raw.phase = phase;
    }
    /// Set `PS_FLAG_*` bits.
    pub fn set_flags(&mut self, flags: u32) {
        self.raw.flags = flags;
    }
}

/// # Safety
/// `ptr` must be valid for `len` elements (or `len == 0`).
pub(crate) unsafe fn slice<'a, T>(ptr: *const T, len: usize) -> &'a [T] {
    if len == 0 || ptr.is_null() {
        &[]
    } else {
        // SAFETY: caller's contract.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
}

/// # Safety
/// `ptr` must be valid and unaliased for `len` elements (or `len == 0`).
pub(crate) unsafe fn slice_mut<'a, T>(ptr: *mut T, len: usize) -> &'a mut [T] {
    if len == 0 || ptr.is_null() {
        &mut []
    } else {
        // SAFETY: caller's contract.
        unsafe { std::slice::from_raw_parts_mut(ptr, len) }
    }
}
