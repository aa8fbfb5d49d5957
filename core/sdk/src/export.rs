//! The exported plugin table and the `extern "C"` shims around [`Task`]:
//! generic over the task type, instantiated into the table by
//! [`export_task!`](crate::export_task). Panics never cross the boundary.

use crate::abi::{
    self, PS_ERR, PS_ERR_PANIC, PS_ERR_PARAMS, PS_OK, PsContext, PsCreateInfo, PsErrorBuf,
    PsPluginTable, PsStatus, PsStr, PsTaskOutput, PsTaskShape,
};
use crate::context::slice;
use crate::{Context, Output, Setup, Shape, Task, parse_params};
use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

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
/// the crate's; override with `export_task!(T, name = "x")` or
/// `export_task!(T, name = "x", version = "1.2.3")`.
#[macro_export]
macro_rules! export_task {
    ($ty:ty) => {
        $crate::export_task!(
            $ty,
            name = env!("CARGO_PKG_NAME"),
            version = env!("CARGO_PKG_VERSION")
        );
    };
    ($ty:ty, name = $name:expr) => {
        $crate::export_task!($ty, name = $name, version = env!("CARGO_PKG_VERSION"));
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

impl<T> Instance<T> {
    /// The status of a caught call: its error's message, or the panic's
    /// (which poisons the instance until a successful reset).
    fn status(
        &mut self,
        result: std::thread::Result<Result<(), crate::TaskError>>,
        error: PsErrorBuf,
    ) -> PsStatus {
        match result {
            Ok(Ok(())) => PS_OK,
            Ok(Err(e)) => {
                write_error(error, e.message());
                PS_ERR
            }
            Err(payload) => {
                self.poisoned = true;
                write_error(error, panic_message(payload.as_ref()));
                PS_ERR_PANIC
            }
        }
    }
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
                form: shape.form.code(),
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
    inst.status(result, error)
}

unsafe extern "C" fn reset_shim<T: Task>(instance: *mut c_void, error: PsErrorBuf) -> PsStatus {
    if instance.is_null() {
        return PS_ERR;
    }
    // SAFETY: `instance` came from create_shim::<T>.
    let inst = unsafe { &mut *instance.cast::<Instance<T>>() };
    let result = catch_unwind(AssertUnwindSafe(|| inst.task.reset()));
    let status = inst.status(result, error);
    if status == PS_OK {
        inst.poisoned = false;
    }
    status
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
