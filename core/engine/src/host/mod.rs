//! Plugin host: finds, loads and checks task plugins, and owns their instances.
//!
//! Loading reads the exported `priostack_plugin` table (a data symbol) and
//! checks ABI major version, table size and layout hash before any function of
//! the library is called. Every [`TaskInstance`] holds an `Arc` of its
//! [`Plugin`], so a library stays mapped as long as anything created from it is
//! alive, whatever order the host drops things in.

use crate::robot::RobotModel;
pub use priostack_abi::Form;
use priostack_abi::{
    ABI_MAJOR, ENTRY_SYMBOL, LAYOUT_HASH, PS_OK, PsContext, PsCreateInfo, PsErrorBuf,
    PsPluginTable, PsSlice, PsStatus, PsStr, PsTaskOutput, PsTaskShape,
};

pub mod call;
pub mod isolated;
use std::ffi::c_void;
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::Arc;

static EMPTY_PARAMS: std::sync::LazyLock<toml::Value> =
    std::sync::LazyLock::new(|| toml::Value::Table(toml::Table::new()));

/// Most rows one task may report in its shape: checked before any buffer
/// is sized from it (4096 rows of a 7-joint robot are 229 KiB of Jacobian).
pub const MAX_ROWS: usize = 4096;

/// Bytes reserved for a plugin's error message.
const ERROR_CAPACITY: usize = 1024;

/// Loading a plugin library failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// No library of that name on the search path.
    #[error("plugin `{name}` not found; searched: {}", searched.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    NotFound {
        /// Requested name.
        name: String,
        /// Files tried.
        searched: Vec<PathBuf>,
    },
    /// The dynamic loader refused the file.
    #[error("{}: cannot load library: {source}", path.display())]
    Open {
        /// Library path.
        path: PathBuf,
        /// Loader error.
        source: libloading::Error,
    },
    /// The library exports no `priostack_plugin` table.
    #[error("{}: not a priostack plugin (no `priostack_plugin` symbol)", path.display())]
    NotAPlugin {
        /// Library path.
        path: PathBuf,
    },
    /// Built against another ABI major version.
    #[error("{}: ABI major version mismatch: expected {expected}, found {found}", path.display())]
    AbiMajor {
        /// Library path.
        path: PathBuf,
        /// Host's major.
        expected: u32,
        /// Plugin's major.
        found: u32,
    },
    /// The plugin's table is smaller than this host needs.
    #[error("{}: plugin table size mismatch: expected at least {expected} bytes, found {found}", path.display())]
    TableSize {
        /// Host's table size.
        path: PathBuf,
        /// Bytes expected.
        expected: usize,
        /// Bytes found.
        found: usize,
    },
    /// Same version numbers but different struct layouts.
    #[error("{}: ABI layout hash mismatch: expected {expected:#018x}, found {found:#018x} (built against a different priostack_abi.h?)", path.display())]
    LayoutHash {
        /// Library path.
        path: PathBuf,
        /// Host's hash.
        expected: u64,
        /// Plugin's hash.
        found: u64,
    },
    /// A mandatory function pointer is null.
    #[error("{}: plugin table lacks `{missing}`", path.display())]
    Incomplete {
        /// Library path.
        path: PathBuf,
        /// Field name.
        missing: &'static str,
    },
    /// Name or version is not UTF-8.
    #[error("{}: plugin name/version is not valid UTF-8", path.display())]
    BadString {
        /// Library path.
        path: PathBuf,
    },
}

/// A loaded, checked plugin library.
pub struct Plugin {
    table: PsPluginTable,
    name: String,
    version: String,
    path: PathBuf,
    // Dropped last: the table's pointers point into this library.
    _lib: libloading::Library,
}

impl std::fmt::Debug for Plugin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Plugin")
            .field("name", &self.name)
            .field("version", &self.version)
            .field("path", &self.path)
            .finish()
    }
}

// SAFETY: the table is immutable static data of the library; plugin instances
// are driven from one thread at a time (TaskInstance is Send, not Sync).
unsafe impl Send for Plugin {}
// SAFETY: as above; &Plugin only exposes immutable data.
unsafe impl Sync for Plugin {}

impl Plugin {
    /// Load and check the library at `path`.
    pub fn load(path: &Path) -> Result<Arc<Plugin>, LoadError> {
        let path = path.to_path_buf();
        // SAFETY: loading a library runs its initialisers; priostack plugins are
        // trusted code chosen by the user in the stack file. Nothing else of the
        // library runs before the checks below.
        let lib = unsafe { libloading::Library::new(&path) }.map_err(|source| LoadError::Open {
            path: path.clone(),
            source,
        })?;
        // SAFETY: the entry symbol is a static PsPluginTable (data, not code);
        // we only take its address here.
        let table_ptr: *const PsPluginTable =
            match unsafe { lib.get::<*const PsPluginTable>(ENTRY_SYMBOL) } {
                Ok(sym) => *sym,
                Err(_) => return Err(LoadError::NotAPlugin { path }),
            };
        if table_ptr.is_null() {
            return Err(LoadError::NotAPlugin { path });
        }
        // SAFETY: the first four fields are frozen across all ABI versions, so
        // they can be read from any priostack table without knowing its size.
        let (major, size, hash) = unsafe {
            (
                std::ptr::addr_of!((*table_ptr).abi_major).read(),
                std::ptr::addr_of!((*table_ptr).struct_size).read(),
                std::ptr::addr_of!((*table_ptr).layout_hash).read(),
            )
        };
        if major != ABI_MAJOR {
            return Err(LoadError::AbiMajor {
                path,
                expected: ABI_MAJOR,
                found: major,
            });
        }
        let need = std::mem::size_of::<PsPluginTable>();
        if size < need {
            return Err(LoadError::TableSize {
                path,
                expected: need,
                found: size,
            });
        }
        if hash != LAYOUT_HASH {
            return Err(LoadError::LayoutHash {
                path,
                expected: LAYOUT_HASH,
                found: hash,
            });
        }
        // SAFETY: size and layout checked: the table is a complete PsPluginTable.
        let table = unsafe { table_ptr.read() };
        for (missing, present) in [
            ("create", table.create.is_some()),
            ("update", table.update.is_some()),
            ("destroy", table.destroy.is_some()),
        ] {
            if !present {
                return Err(LoadError::Incomplete { path, missing });
            }
        }
        let text = |s: PsStr| -> Option<String> {
            if s.len == 0 {
                return Some(String::new());
            }
            if s.ptr.is_null() {
                return None;
            }
            // SAFETY: the table points at static bytes of the library.
            let bytes = unsafe { std::slice::from_raw_parts(s.ptr, s.len) };
            std::str::from_utf8(bytes).ok().map(str::to_owned)
        };
        let (Some(name), Some(version)) = (text(table.name), text(table.version)) else {
            return Err(LoadError::BadString { path });
        };
        Ok(Arc::new(Plugin {
            table,
            name,
            version,
            path,
            _lib: lib,
        }))
    }

    /// Plugin name from its table.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Plugin version from its table.
    pub fn version(&self) -> &str {
        &self.version
    }
    /// Library file.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// ABI minor version the plugin was built with.
    pub fn abi_minor(&self) -> u32 {
        self.table.abi_minor
    }
}

/// File names a plugin called `name` may have on this platform.
pub fn library_file_names(name: &str) -> Vec<String> {
    let (prefix, suffix) = (std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let mut v = vec![format!("{prefix}{name}{suffix}")];
    if !prefix.is_empty() {
        v.push(format!("{name}{suffix}"));
    }
    v
}

/// The plugin search path: the stack's `plugin_path`, then
/// `$PRIOSTACK_PLUGIN_PATH` (`:`-separated), then the directory of the running
/// executable and its `plugins/` subdirectory.
pub fn search_path(stack_dirs: &[PathBuf]) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = stack_dirs.to_vec();
    if let Some(env) = std::env::var_os("PRIOSTACK_PLUGIN_PATH") {
        dirs.extend(std::env::split_paths(&env));
    }
    if let Some(exe_dir) = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
    {
        dirs.push(exe_dir.join("plugins"));
        dirs.push(exe_dir.clone());
        // Test and example binaries live in target/<profile>/{deps,examples};
        // the workspace's cdylibs one level up.
        if (exe_dir.ends_with("deps") || exe_dir.ends_with("examples"))
            && let Some(parent) = exe_dir.parent()
        {
            dirs.push(parent.to_path_buf());
        }
    }
    dirs
}

/// Find the library of plugin `name` in `dirs` (first match wins).
pub fn find_plugin(name: &str, dirs: &[PathBuf]) -> Result<PathBuf, LoadError> {
    let mut searched = Vec::new();
    for dir in dirs {
        for file in library_file_names(name) {
            let candidate = dir.join(&file);
            if candidate.is_file() {
                return Ok(candidate);
            }
            searched.push(candidate);
        }
    }
    Err(LoadError::NotFound {
        name: name.to_owned(),
        searched,
    })
}

/// What a task instance needs to be created; borrowed from the runtime.
#[derive(Debug, Clone, Copy)]
pub struct CreateArgs<'a> {
    /// The robot: joint and link names, limits, tip link.
    pub robot: &'a RobotModel,
    /// Control rate.
    pub rate_hz: f64,
    /// Task name.
    pub task_name: &'a str,
    /// Stack file path.
    pub stack_path: &'a Path,
    /// Stack file text.
    pub stack_text: &'a str,
    /// Index in `[[task]]`.
    pub task_index: usize,
    /// Declared inputs.
    pub inputs: &'a [String],
    /// The task's `params` table, served to C plugins through `param_f64`.
    pub params: Option<&'a toml::Value>,
}

/// `param_f64` service: dotted-key lookup of a number in the task's params.
unsafe extern "C" fn param_f64(params: *const c_void, key: PsStr, out: *mut f64) -> PsStatus {
    if params.is_null() || out.is_null() {
        return priostack_abi::PS_ERR_PARAMS;
    }
    // SAFETY: `params` is the &toml::Value set by TaskInstance::create for the
    // duration of the create call; `key` is the plugin's valid UTF-8 (checked).
    let (value, key) = unsafe {
        let bytes = if key.len == 0 {
            &[][..]
        } else {
            std::slice::from_raw_parts(key.ptr, key.len)
        };
        (&*params.cast::<toml::Value>(), std::str::from_utf8(bytes))
    };
    let Ok(key) = key else {
        return priostack_abi::PS_ERR_PARAMS;
    };
    let mut v = value;
    for part in key.split('.') {
        let next = match v {
            toml::Value::Array(a) => part.parse::<usize>().ok().and_then(|i| a.get(i)),
            _ => v.get(part),
        };
        match next {
            Some(next) => v = next,
            None => return priostack_abi::PS_ERR_PARAMS,
        }
    }
    let number = match v {
        toml::Value::Float(f) => *f,
        toml::Value::Integer(i) => *i as f64,
        _ => return priostack_abi::PS_ERR_PARAMS,
    };
    // SAFETY: checked non-null; the plugin passes a writable f64.
    unsafe { *out = number };
    PS_OK
}

/// Creating a task instance failed.
#[derive(Debug, thiserror::Error)]
pub enum CreateError {
    /// The plugin's `create` returned an error.
    #[error("task `{task}` (plugin {plugin}): create failed (status {status}): {message}")]
    Plugin {
        /// Task name.
        task: String,
        /// Plugin name and version.
        plugin: String,
        /// Status code.
        status: PsStatus,
        /// The plugin's message.
        message: String,
    },
    /// The plugin reported an unusable shape.
    #[error("task `{task}` (plugin {plugin}): invalid shape: {message}")]
    Shape {
        /// Task name.
        task: String,
        /// Plugin name and version.
        plugin: String,
        /// What is wrong.
        message: String,
    },
}

/// A task's `update` failed. Borrows the message from the instance's buffer so
/// reporting an error does not allocate on the cycle.
#[derive(Debug)]
pub struct UpdateError<'a> {
    /// Status code (`PS_ERR_PANIC` for a caught panic).
    pub status: PsStatus,
    /// The plugin's message.
    pub message: &'a str,
}

/// One live instance of a task plugin.
pub struct TaskInstance {
    instance: NonNull<c_void>,
    update: priostack_abi::PsUpdateFn,
    reset: Option<priostack_abi::PsResetFn>,
    destroy: priostack_abi::PsDestroyFn,
    max_rows: usize,
    form: Form,
    error: Box<[u8]>,
    error_len: usize,
    // Keeps the library mapped while the instance exists.
    plugin: Arc<Plugin>,
}

// SAFETY: an instance is used from one thread at a time (&mut self), which is
// the ABI's threading contract; moving it between threads is allowed.
unsafe impl Send for TaskInstance {}

impl TaskInstance {
    /// Create `plugin`'s instance for `task` of `stack` (its name, params,
    /// inputs and place in the file): the one way the runtime and the
    /// plugin host create tasks, so both hand a plugin the same arguments.
    pub fn create_for(
        plugin: Arc<Plugin>,
        robot: &RobotModel,
        stack: &crate::config::Stack,
        task: &crate::config::TaskSection,
    ) -> Result<TaskInstance, CreateError> {
        let params = toml::Value::Table(task.params.clone());
        TaskInstance::create(
            plugin,
            &CreateArgs {
                robot,
                rate_hz: stack.robot.rate_hz,
                task_name: &task.name,
                stack_path: &stack.path,
                stack_text: &stack.text,
                task_index: task.index,
                inputs: &task.uses,
                params: Some(&params),
            },
        )
    }

    /// Create an instance of `plugin` for one task of the stack.
    pub fn create(plugin: Arc<Plugin>, args: &CreateArgs<'_>) -> Result<TaskInstance, CreateError> {
        let strs = |v: &[String]| v.iter().map(|s| PsStr::new(s)).collect::<Vec<_>>();
        let robot = args.robot;
        let limits = robot.limits();
        let links = strs(robot.link_names());
        let joints = strs(robot.joint_names());
        let inputs = strs(args.inputs);
        let stack_path = args.stack_path.to_string_lossy();
        let slice = |s: &[f64]| PsSlice {
            ptr: s.as_ptr(),
            len: s.len(),
        };
        let info = PsCreateInfo {
            struct_size: std::mem::size_of::<PsCreateInfo>(),
            dof: robot.dof() as u32,
            links: links.len() as u32,
            link_names: links.as_ptr(),
            joint_names: joints.as_ptr(),
            tip_link: robot.tip() as u32,
            reserved: 0,
            q_min: slice(&limits.q_min),
            q_max: slice(&limits.q_max),
            qd_max: slice(&limits.qd_max),
            rate_hz: args.rate_hz,
            task_name: PsStr::new(args.task_name),
            stack_path: PsStr::new(&stack_path),
            stack_text: PsStr::new(args.stack_text),
            task_index: args.task_index as u32,
            inputs: inputs.len() as u32,
            input_names: inputs.as_ptr(),
            params: args
                .params
                .map_or(&*EMPTY_PARAMS as *const toml::Value, |p| {
                    p as *const toml::Value
                })
                .cast(),
            param_f64: Some(param_f64),
        };
        let mut shape = PsTaskShape::default();
        let mut instance: *mut c_void = std::ptr::null_mut();
        let mut error = vec![0u8; ERROR_CAPACITY].into_boxed_slice();
        let mut error_len = 0usize;
        let buf = PsErrorBuf {
            ptr: error.as_mut_ptr(),
            cap: error.len(),
            len: &mut error_len,
        };
        let create = plugin.table.create.expect("checked at load");
        // SAFETY: all pointers in `info` borrow data that outlives the call; the
        // out-pointers are valid locals.
        let status = unsafe { create(&info, &mut shape, &mut instance, buf) };
        let label = format!("{} {}", plugin.name, plugin.version);
        if status != PS_OK {
            let message =
                String::from_utf8_lossy(&error[..error_len.min(error.len())]).into_owned();
            return Err(CreateError::Plugin {
                task: args.task_name.to_owned(),
                plugin: label,
                status,
                message,
            });
        }
        let Some(instance) = NonNull::new(instance) else {
            return Err(CreateError::Shape {
                task: args.task_name.to_owned(),
                plugin: label,
                message: "create returned OK but no instance".into(),
            });
        };
        let form = match Form::from_code(shape.form) {
            Some(form) => form,
            None => {
                let other = shape.form;
                // SAFETY: the instance came from this plugin's create.
                unsafe { plugin.table.destroy.expect("checked")(instance.as_ptr()) };
                return Err(CreateError::Shape {
                    task: args.task_name.to_owned(),
                    plugin: label,
                    message: format!("unknown form {other}"),
                });
            }
        };
        if shape.max_rows as usize > MAX_ROWS {
            // SAFETY: the instance came from this plugin's create.
            unsafe { plugin.table.destroy.expect("checked")(instance.as_ptr()) };
            return Err(CreateError::Shape {
                task: args.task_name.to_owned(),
                plugin: label,
                message: format!(
                    "max_rows = {} exceeds the host's limit of {MAX_ROWS} rows per task",
                    shape.max_rows
                ),
            });
        }
        let table = plugin.table;
        Ok(TaskInstance {
            instance,
            update: table.update.expect("checked at load"),
            reset: table.reset,
            destroy: table.destroy.expect("checked at load"),
            max_rows: shape.max_rows as usize,
            form,
            error,
            error_len: 0,
            plugin,
        })
    }

    /// Largest row count.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }
    /// Output form.
    pub fn form(&self) -> Form {
        self.form
    }
    /// The plugin this instance came from.
    pub fn plugin(&self) -> &Arc<Plugin> {
        &self.plugin
    }

    /// Run the task for one cycle. Allocation-free.
    pub fn update(
        &mut self,
        ctx: &PsContext,
        out: &mut PsTaskOutput,
    ) -> Result<(), UpdateError<'_>> {
        let (update, instance) = (self.update, self.instance.as_ptr());
        // SAFETY: the instance is live; ctx and out are valid for the call and
        // sized from this instance's shape by the caller.
        self.call(|buf| unsafe { update(instance, ctx, out, buf) })
    }

    /// Reset the task's internal state.
    pub fn reset(&mut self) -> Result<(), UpdateError<'_>> {
        let Some(reset) = self.reset else {
            return Ok(());
        };
        let instance = self.instance.as_ptr();
        // SAFETY: the instance is live.
        self.call(|buf| unsafe { reset(instance, buf) })
    }

    /// One call with a fresh error buffer; its status and message.
    fn call(&mut self, f: impl FnOnce(PsErrorBuf) -> PsStatus) -> Result<(), UpdateError<'_>> {
        self.error_len = 0;
        let status = f(PsErrorBuf {
            ptr: self.error.as_mut_ptr(),
            cap: self.error.len(),
            len: &mut self.error_len,
        });
        if status == PS_OK {
            Ok(())
        } else {
            Err(UpdateError {
                status,
                message: self.message(),
            })
        }
    }

    fn message(&self) -> &str {
        let bytes = &self.error[..self.error_len.min(self.error.len())];
        match std::str::from_utf8(bytes) {
            Ok(s) => s,
            // A C plugin may write invalid UTF-8: keep the valid prefix.
            Err(e) => std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or(""),
        }
    }
}

impl Drop for TaskInstance {
    fn drop(&mut self) {
        // SAFETY: created by this plugin's create, destroyed exactly once; the
        // library is still mapped because `self.plugin` is dropped after this.
        unsafe { (self.destroy)(self.instance.as_ptr()) };
    }
}
