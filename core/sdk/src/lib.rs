//! The safe Rust side of the priostack plugin ABI, for plugin authors.
//!
//! Implement [`Task`] for a type, then export it with [`export_task!`]:
//!
//! ```
//! use priostack_sdk::{Context, Form, Output, Setup, Shape, Task, TaskError};
//!
//! #[derive(serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Params { gain: f64 }
//!
//! /// Drives joint 0 towards zero: one row, reference form.
//! struct Hold { gain: f64 }
//!
//! impl Task for Hold {
//!     type Params = Params;
//!     fn new(params: Params, _setup: &Setup) -> Result<Self, TaskError> {
//!         Ok(Hold { gain: params.gain })
//!     }
//!     fn shape(&self) -> Shape { Shape { max_rows: 1, form: Form::Reference } }
//!     fn update(&mut self, ctx: &Context, out: &mut Output) -> Result<(), TaskError> {
//!         out.set_rows(1);
//!         out.jacobian_row(0).fill(0.0);
//!         out.jacobian_row(0)[0] = 1.0;
//!         out.reference()[0] = -self.gain * ctx.q()[0];
//!         out.activation()[0] = 1.0;
//!         Ok(())
//!     }
//! }
//! priostack_sdk::export_task!(Hold);
//! # fn main() {}
//! ```
//!
//! The macro generates the exported `priostack_plugin` table and `extern "C"`
//! shims around the trait methods. The shims catch panics (they never cross the
//! boundary; the instance is poisoned and every later call fails), copy error
//! messages into the host's buffer, and deserialise `Params` from the task's
//! table in the stack file with `file:line:column` errors.

pub use priostack_abi as abi;
/// Re-exported so plugins need no direct dependency to declare `Params`.
pub use serde;
/// Re-exported for plugins that read TOML files of their own (for example waypoints).
pub use toml;

use abi::{
    PS_ERR, PS_ERR_PANIC, PS_ERR_PARAMS, PS_FORM_GRADIENT, PS_FORM_REFERENCE, PS_OK, PsContact,
    PsContext, PsCreateInfo, PsErrorBuf, PsFrame, PsInput, PsObstacle, PsPluginTable, PsStatus,
    PsStr, PsTaskOutput, PsTaskShape,
};
use std::borrow::Cow;
use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

mod params;
pub mod testing;
pub use params::{ParamsError, line_col, parse_params};

/// How a task's output is composed (DESIGN §5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// Task-space reference `ẋ`, composed through the pseudo-inverse.
    Reference,
    /// Joint-space vector `v`, added through the null-space projector (eq. 6).
    Gradient,
}

/// Output buffer sizes a task needs, fixed at creation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Largest number of rows the task will ever fill.
    pub max_rows: usize,
    /// Output form.
    pub form: Form,
}

/// An error from a task. Constructing one from a `&'static str` does not
/// allocate, so `update` can fail without touching the heap.
#[derive(Debug, Clone)]
pub struct TaskError(Cow<'static, str>);

impl TaskError {
    /// An error with a static message (no allocation).
    pub const fn new(message: &'static str) -> Self {
        Self(Cow::Borrowed(message))
    }
    /// An error with a formatted message (allocates; use outside the cycle).
    pub fn msg(message: impl std::fmt::Display) -> Self {
        Self(Cow::Owned(message.to_string()))
    }
    /// The message.
    pub fn message(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for TaskError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for TaskError {}

impl From<ParamsError> for TaskError {
    fn from(e: ParamsError) -> Self {
        TaskError::msg(e)
    }
}

/// A task plugin. Only `new`, `shape` and `update` are mandatory.
pub trait Task: Sized + Send + 'static {
    /// Parameters, deserialised from the task's `params` table in the stack file.
    /// Use `#[serde(deny_unknown_fields)]` so typos are errors.
    type Params: serde::de::DeserializeOwned;

    /// Build the task. May allocate, read files and validate; not on the cycle.
    fn new(params: Self::Params, setup: &Setup) -> Result<Self, TaskError>;

    /// Output buffer sizes; called once, right after `new`.
    fn shape(&self) -> Shape;

    /// Fill the outputs for this cycle: set the row count, the first `rows`
    /// rows of the Jacobian, the reference (or the gradient) and activations.
    /// Must not allocate, block or take unbounded time.
    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError>;

    /// Forget internal state (for example restart from the first waypoint).
    fn reset(&mut self) -> Result<(), TaskError> {
        Ok(())
    }
}

/// What a task knows at creation: the robot, the stack file, its inputs.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Number of joints.
    pub dof: usize,
    /// Link names; index = link index in frames and Jacobian requests.
    pub link_names: Vec<String>,
    /// Joint names.
    pub joint_names: Vec<String>,
    /// End-effector link index.
    pub tip_link: usize,
    /// Lower joint limits.
    pub q_min: Vec<f64>,
    /// Upper joint limits.
    pub q_max: Vec<f64>,
    /// Joint velocity limits.
    pub qd_max: Vec<f64>,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Task name in the stack.
    pub task_name: String,
    /// Stack file path.
    pub stack_path: PathBuf,
    /// Declared inputs (`uses`), in order.
    pub inputs: Vec<String>,
}

impl Setup {
    /// Index of a link by name.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.link_names.iter().position(|l| l == name)
    }

    /// Resolve a path written in the stack file (relative to the stack file's
    /// directory).
    pub fn resolve(&self, path: &str) -> PathBuf {
        let p = Path::new(path);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.stack_path.parent().unwrap_or(Path::new(".")).join(p)
        }
    }
}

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

/// Smooth activation functions of Simetti & Casalino (the paper's ref. [31]).
pub mod activation {
    use std::f64::consts::PI;

    /// Decreasing bell: 1 for `x <= lo`, 0 for `x >= hi`, `½cos(π(x−lo)/(hi−lo)) + ½` between.
    pub fn dec(lo: f64, hi: f64, x: f64) -> f64 {
        if x <= lo {
            1.0
        } else if x >= hi {
            0.0
        } else {
            0.5 * (PI * (x - lo) / (hi - lo)).cos() + 0.5
        }
    }

    /// Increasing bell: 0 for `x <= lo`, 1 for `x >= hi`.
    pub fn inc(lo: f64, hi: f64, x: f64) -> f64 {
        1.0 - dec(lo, hi, x)
    }
}

/// Checks plugins run on their parameters in `new`, with uniform messages.
pub mod validate {
    use crate::TaskError;

    /// `v` must be finite and > 0.
    pub fn positive(name: &str, v: f64) -> Result<(), TaskError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(TaskError::msg(format!(
                "{name} must be finite and > 0, got {v}"
            )))
        }
    }

    /// An activation ramp between two thresholds: `0 <= lo < hi`, both finite.
    pub fn ramp(lo_name: &str, lo: f64, hi_name: &str, hi: f64) -> Result<(), TaskError> {
        if lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi > lo {
            Ok(())
        } else {
            Err(TaskError::msg(format!(
                "activation needs 0 <= {lo_name} < {hi_name}, got {lo_name} = {lo}, {hi_name} = {hi}"
            )))
        }
    }

    /// A count that must be at least 1.
    pub fn at_least_one(name: &str, n: usize) -> Result<(), TaskError> {
        if n >= 1 {
            Ok(())
        } else {
            Err(TaskError::msg(format!("{name} must be at least 1")))
        }
    }
}

/// Row-major small-matrix helpers plugins commonly need.
pub mod linalg {
    /// `out[c] = Σ_r w[r] · m[r][c]` for a row-major `rows × cols` matrix.
    pub fn weighted_row_sum(m: &[f64], rows: usize, cols: usize, w: &[f64], out: &mut [f64]) {
        out[..cols].fill(0.0);
        for r in 0..rows {
            let row = &m[r * cols..(r + 1) * cols];
            for (o, v) in out[..cols].iter_mut().zip(row) {
                *o += w[r] * v;
            }
        }
    }

    /// Euclidean norm.
    pub fn norm(v: &[f64]) -> f64 {
        v.iter().map(|x| x * x).sum::<f64>().sqrt()
    }
}

// ---------------------------------------------------------------------------
// The extern "C" shims. Generic over the task type; `export_task!` instantiates
// them into the table.

/// The exported table, made `Sync` so it can live in a `static`.
#[repr(transparent)]
pub struct StaticTable(pub PsPluginTable);

// SAFETY: the table is immutable and only holds pointers to static strings and
// functions, which are safe to share between threads.
unsafe impl Sync for StaticTable {}

impl StaticTable {
    /// The table for task type `T`.
    pub const fn new<T: Task>(name: &'static str, version: &'static str) -> Self {
        StaticTable(PsPluginTable {
            abi_major: abi::ABI_MAJOR,
            abi_minor: abi::ABI_MINOR,
            struct_size: std::mem::size_of::<PsPluginTable>(),
            layout_hash: abi::LAYOUT_HASH,
            name: PsStr::new(name),
            version: PsStr::new(version),
            create: Some(create_shim::<T>),
            update: Some(update_shim::<T>),
            reset: Some(reset_shim::<T>),
            destroy: Some(destroy_shim::<T>),
        })
    }
}

/// Export a [`Task`] type as this library's plugin. Name and version default to
/// the crate's; override with `export_task!(T, name = "x", version = "1.2.3")`.
#[macro_export]
macro_rules! export_task {
    ($ty:ty) => {
        $crate::export_task!(
            $ty,
            name = env!("CARGO_PKG_NAME"),
            version = env!("CARGO_PKG_VERSION")
        );
    };
    ($ty:ty, name = $name:expr, version = $version:expr) => {
        /// The plugin table read by the priostack host (ABI entry symbol).
        #[allow(non_upper_case_globals)]
        #[unsafe(no_mangle)]
        pub static priostack_plugin: $crate::StaticTable =
            $crate::StaticTable::new::<$ty>($name, $version);
    };
}

struct Instance<T> {
    task: T,
    dof: usize,
    shape: Shape,
    poisoned: bool,
}

/// Copy a message into the host's error buffer, truncated on a char boundary.
fn write_error(buf: PsErrorBuf, message: &str) {
    if buf.ptr.is_null() || buf.len.is_null() {
        return;
    }
    let mut n = message.len().min(buf.cap);
    while n > 0 && !message.is_char_boundary(n) {
        n -= 1;
    }
    // SAFETY: the host owns `cap` writable bytes at ptr and a usize at len.
    unsafe {
        std::ptr::copy_nonoverlapping(message.as_ptr(), buf.ptr, n);
        *buf.len = n;
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s
    } else {
        "non-string panic payload"
    }
}

/// # Safety
/// `ptr` must be valid for `len` elements (or `len == 0`).
unsafe fn slice<'a, T>(ptr: *const T, len: usize) -> &'a [T] {
    if len == 0 || ptr.is_null() {
        &[]
    } else {
        // SAFETY: caller's contract.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
}

/// # Safety
/// `ptr` must be valid and unaliased for `len` elements (or `len == 0`).
unsafe fn slice_mut<'a, T>(ptr: *mut T, len: usize) -> &'a mut [T] {
    if len == 0 || ptr.is_null() {
        &mut []
    } else {
        // SAFETY: caller's contract.
        unsafe { std::slice::from_raw_parts_mut(ptr, len) }
    }
}

/// # Safety
/// `info` must describe valid host data for the call.
unsafe fn setup_from(info: &PsCreateInfo) -> Setup {
    // SAFETY: the host passes arrays of the stated lengths (caller's contract).
    unsafe {
        let names =
            |p: *const PsStr, n: usize| slice(p, n).iter().map(|s| s.as_str().to_owned()).collect();
        Setup {
            dof: info.dof as usize,
            link_names: names(info.link_names, info.links as usize),
            joint_names: names(info.joint_names, info.dof as usize),
            tip_link: info.tip_link as usize,
            q_min: slice(info.q_min.ptr, info.q_min.len).to_vec(),
            q_max: slice(info.q_max.ptr, info.q_max.len).to_vec(),
            qd_max: slice(info.qd_max.ptr, info.qd_max.len).to_vec(),
            rate_hz: info.rate_hz,
            task_name: info.task_name.as_str().to_owned(),
            stack_path: PathBuf::from(info.stack_path.as_str()),
            inputs: names(info.input_names, info.inputs as usize),
        }
    }
}

unsafe extern "C" fn create_shim<T: Task>(
    info: *const PsCreateInfo,
    shape_out: *mut PsTaskShape,
    instance_out: *mut *mut c_void,
    error: PsErrorBuf,
) -> PsStatus {
    let result = catch_unwind(AssertUnwindSafe(
        || -> Result<(*mut c_void, PsTaskShape), (PsStatus, String)> {
            if info.is_null() || shape_out.is_null() || instance_out.is_null() {
                return Err((PS_ERR, "null pointer passed to create".into()));
            }
            // SAFETY: non-null, and the host passes a valid PsCreateInfo for the call.
            let info = unsafe { &*info };
            if info.struct_size < std::mem::size_of::<PsCreateInfo>() {
                return Err((
                    PS_ERR,
                    format!(
                        "host PsCreateInfo is {} bytes, plugin needs {}",
                        info.struct_size,
                        std::mem::size_of::<PsCreateInfo>()
                    ),
                ));
            }
            // SAFETY: validated host data.
            let setup = unsafe { setup_from(info) };
            // SAFETY: the stack text is valid UTF-8 owned by the host for the call.
            let text = unsafe { info.stack_text.as_str() };
            let params: T::Params = parse_params(
                text,
                &setup.stack_path,
                info.task_index as usize,
                &setup.task_name,
            )
            .map_err(|e| (PS_ERR_PARAMS, e.to_string()))?;
            let task = T::new(params, &setup).map_err(|e| (PS_ERR, e.to_string()))?;
            let shape = task.shape();
            let raw_shape = PsTaskShape {
                max_rows: shape.max_rows as u32,
                form: match shape.form {
                    Form::Reference => PS_FORM_REFERENCE,
                    Form::Gradient => PS_FORM_GRADIENT,
                },
            };
            let inst = Box::new(Instance {
                task,
                dof: setup.dof,
                shape,
                poisoned: false,
            });
            Ok((Box::into_raw(inst).cast(), raw_shape))
        },
    ));
    match result {
        Ok(Ok((ptr, shape))) => {
            // SAFETY: checked non-null above.
            unsafe {
                *shape_out = shape;
                *instance_out = ptr;
            }
            PS_OK
        }
        Ok(Err((status, msg))) => {
            write_error(error, &msg);
            status
        }
        Err(payload) => {
            write_error(error, panic_message(payload.as_ref()));
            PS_ERR_PANIC
        }
    }
}

unsafe extern "C" fn update_shim<T: Task>(
    instance: *mut c_void,
    context: *const PsContext,
    output: *mut PsTaskOutput,
    error: PsErrorBuf,
) -> PsStatus {
    if instance.is_null() || context.is_null() || output.is_null() {
        write_error(error, "null pointer passed to update");
        return PS_ERR;
    }
    // SAFETY: `instance` came from create_shim::<T> and the host serialises calls.
    let inst = unsafe { &mut *instance.cast::<Instance<T>>() };
    if inst.poisoned {
        write_error(error, "task panicked earlier; instance is poisoned");
        return PS_ERR_PANIC;
    }
    let result = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the host passes a valid context and buffers of the task's shape.
        let (ctx, mut out) = unsafe {
            (
                Context::from_raw(&*context, inst.dof),
                Output::from_raw(&mut *output, inst.shape.max_rows, inst.dof),
            )
        };
        inst.task.update(&ctx, &mut out)
    }));
    match result {
        Ok(Ok(())) => PS_OK,
        Ok(Err(e)) => {
            write_error(error, e.message());
            PS_ERR
        }
        Err(payload) => {
            inst.poisoned = true;
            write_error(error, panic_message(payload.as_ref()));
            PS_ERR_PANIC
        }
    }
}

unsafe extern "C" fn reset_shim<T: Task>(instance: *mut c_void, error: PsErrorBuf) -> PsStatus {
    if instance.is_null() {
        return PS_ERR;
    }
    // SAFETY: `instance` came from create_shim::<T>.
    let inst = unsafe { &mut *instance.cast::<Instance<T>>() };
    match catch_unwind(AssertUnwindSafe(|| inst.task.reset())) {
        Ok(Ok(())) => {
            inst.poisoned = false;
            PS_OK
        }
        Ok(Err(e)) => {
            write_error(error, e.message());
            PS_ERR
        }
        Err(payload) => {
            inst.poisoned = true;
            write_error(error, panic_message(payload.as_ref()));
            PS_ERR_PANIC
        }
    }
}

unsafe extern "C" fn destroy_shim<T: Task>(instance: *mut c_void) {
    if instance.is_null() {
        return;
    }
    // SAFETY: `instance` came from Box::into_raw in create_shim::<T>; the host
    // calls destroy exactly once. A panic in Drop must not unwind into C.
    let _ = catch_unwind(AssertUnwindSafe(|| unsafe {
        drop(Box::from_raw(instance.cast::<Instance<T>>()));
    }));
}
