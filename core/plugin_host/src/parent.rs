//! The controller's side: starting a plugin host process per isolated task,
//! calling it every cycle, and turning whatever it does (answer, crash,
//! exit, hang, leak, garbage) into an output or a fault of that task.
//!
//! A host is started with `setpgid` (its own process group, so a plugin's
//! forks die with it), `PR_SET_PDEATHSIG = SIGKILL` (it dies with the
//! controller), `PR_SET_NO_NEW_PRIVS`, `RLIMIT_AS = memory_mb` and no core
//! dumps. The death signal fires when the *thread* that forked the host
//! ends, so every host is forked by one launcher thread that lives as long
//! as the process.
//!
//! One call: the request is written into a loaned iceoryx2 sample and a
//! doorbell event wakes the host; the controller then polls the response
//! subscriber (spinning for the first microseconds, yielding after) until
//! the answer with the request's serial arrives or the deadline passes,
//! looking every few polls whether the process is still alive. Nothing on
//! that path allocates; a fault's restart is started on a thread of its own.

use crate::protocol::{
    InputHeader, Kind, MAGIC, Outcome, RequestHeader, Response, Services, Shape, Writer, pad8,
};
use priostack_abi::PsTaskOutput;
use priostack_engine::cycle::keep_message;
use priostack_engine::host::Form;
use priostack_engine::host::call::{CallContext, OutputFault};
use priostack_engine::host::isolated::{
    IsolatedFault, IsolatedTask, PluginIdentity, ProcessFault, RestartState, SpawnError, SpawnSpec,
    Spawner,
};
use priostack_engine::io::{Publisher, Subscriber};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber, Svc};
use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The plugin host program's file name.
pub const HOST_PROGRAM: &str = "priostack-plugin-host";

/// How long a host may take to load its plugin and create the task.
pub const START_TIMEOUT: Duration = Duration::from_secs(20);

/// How long a host may take to reset its plugin.
const RESET_TIMEOUT: Duration = Duration::from_secs(1);

/// How long a host gets to exit by itself when the controller is done with it.
const SHUTDOWN_GRACE: Duration = Duration::from_millis(200);

/// Polls between two looks at whether the host is alive.
const POLLS_PER_LIVENESS_CHECK: u32 = 64;

/// Waiting time spent spinning before yielding the core.
const SPIN: Duration = Duration::from_micros(30);

/// Starts each isolated task in a `priostack-plugin-host` process.
#[derive(Clone, Debug, Default)]
pub struct ProcessSpawner {
    host: Option<PathBuf>,
}

impl ProcessSpawner {
    /// Use the host program at `path` (instead of finding it).
    pub fn with_host(path: impl Into<PathBuf>) -> ProcessSpawner {
        ProcessSpawner {
            host: Some(path.into()),
        }
    }

    /// The host program: as given, else `$PRIOSTACK_PLUGIN_HOST`, else
    /// `priostack-plugin-host` next to the running program (or one folder
    /// up, where cargo puts binaries beside `deps/` test programs).
    pub fn host_program(&self) -> Result<PathBuf, SpawnError> {
        if let Some(p) = &self.host {
            return Ok(p.clone());
        }
        if let Some(p) = std::env::var_os("PRIOSTACK_PLUGIN_HOST") {
            return Ok(PathBuf::from(p));
        }
        let exe = std::env::current_exe().map_err(|e| SpawnError::NoHost(e.to_string()))?;
        let dir = exe.parent().unwrap_or(Path::new("."));
        let candidates = [
            Some(dir.join(HOST_PROGRAM)),
            dir.parent().map(|d| d.join(HOST_PROGRAM)),
        ];
        candidates
            .iter()
            .flatten()
            .find(|p| p.is_file())
            .cloned()
            .ok_or_else(|| {
                SpawnError::NoHost(format!(
                    "`{HOST_PROGRAM}` is neither next to {} nor named by $PRIOSTACK_PLUGIN_HOST \
                     (build it with `cargo build --workspace`)",
                    exe.display()
                ))
            })
    }
}

impl Spawner for ProcessSpawner {
    fn spawn(&self, spec: &SpawnSpec) -> Result<Box<dyn IsolatedTask>, SpawnError> {
        let host = self.host_program()?;
        let spec = Arc::new(spec.clone());
        let conn = Connection::start(&spec, &host, 0)?;
        Ok(Box::new(IsolatedProcess::new(spec, host, conn)))
    }
}

/// A host process, as the controller sees it.
struct HostProcess {
    pid: i32,
    /// Its status has been collected: the pid may belong to someone else now.
    reaped: bool,
}

impl HostProcess {
    /// Collect its status if it has ended (without waiting).
    fn try_reap(&mut self) -> Option<ProcessFault> {
        self.wait(libc::WNOHANG)
    }

    /// Wait for it to end and collect its status.
    fn reap(&mut self) -> Option<ProcessFault> {
        self.wait(0)
    }

    fn wait(&mut self, flags: i32) -> Option<ProcessFault> {
        if self.reaped {
            return None;
        }
        let mut status = 0;
        // SAFETY: an all-zero rusage is a valid value for wait4 to overwrite.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: `pid` is our child, not yet reaped; the out-pointers are
        // valid locals.
        let r = unsafe { libc::wait4(self.pid, &mut status, flags, &mut usage) };
        if r != self.pid {
            return None;
        }
        self.reaped = true;
        // ru_maxrss is in KiB on Linux.
        let peak_mb = (usage.ru_maxrss / 1024).max(0) as u32;
        Some(if libc::WIFSIGNALED(status) {
            ProcessFault::Signal {
                signal: libc::WTERMSIG(status),
                peak_mb,
            }
        } else {
            ProcessFault::Exited {
                code: libc::WEXITSTATUS(status),
                peak_mb,
            }
        })
    }

    /// SIGKILL its whole process group (a plugin's forks included).
    fn kill(&self) {
        if self.reaped {
            return;
        }
        // SAFETY: signalling our own, unreaped child and its group.
        unsafe {
            libc::kill(-self.pid, libc::SIGKILL);
            libc::kill(self.pid, libc::SIGKILL);
        }
    }
}

/// One running host and the ports to it.
struct Connection {
    process: HostProcess,
    serial: u64,
    request: Iox2Publisher,
    response: Iox2Subscriber,
    wake: iceoryx2::port::notifier::Notifier<Svc>,
    _wake_service: iceoryx2::service::port_factory::event::PortFactory<Svc>,
    _node: Iox2Node,
    identity: PluginIdentity,
    form: Form,
    shape: Shape,
}

impl Connection {
    /// Start `spec`'s host (the `generation`-th for this task) and wait
    /// until its task is created.
    fn start(spec: &SpawnSpec, host: &Path, generation: u32) -> Result<Connection, SpawnError> {
        let start = |e: String| SpawnError::Start(e);
        let pid = std::process::id();
        let nonce = priostack_engine::wire::Stamper::fresh_id();
        let prefix = format!(
            "priostack/plugin-host/{pid}/{}/{generation}/{nonce:08x}",
            spec.task_index
        );
        let services = Services::under(&prefix);
        let mut shape = Shape {
            dof: spec.dof,
            links: spec.links,
            contacts: spec.max_contacts,
            obstacles: spec.max_obstacles,
            inputs: spec.input_bytes.len(),
            input_bytes: spec.input_bytes.iter().map(|&b| pad8(b)).sum(),
            max_rows: 0,
        };
        let node = Iox2Node::new(&format!(
            "priostack-{pid}-task{}-{generation}",
            spec.task_index
        ))
        .map_err(|e| start(e.to_string()))?;
        let request = Iox2Publisher::open(&node, &services.request, shape.request_max())
            .map_err(|e| start(e.to_string()))?;
        let wake_name = iceoryx2::prelude::ServiceName::new(&services.wake)
            .map_err(|e| start(format!("{e:?}")))?;
        let wake_service = node
            .node()
            .service_builder(&wake_name)
            .event()
            .open_or_create()
            .map_err(|e| start(format!("iceoryx2 event `{}`: {e:?}", services.wake)))?;
        let wake = wake_service
            .notifier_builder()
            .create()
            .map_err(|e| start(format!("iceoryx2 notifier `{}`: {e:?}", services.wake)))?;

        let mut cmd = Command::new(host);
        cmd.arg("--stack")
            .arg(&spec.stack_path)
            .arg("--task")
            .arg(spec.task_index.to_string())
            .arg("--plugin")
            .arg(&spec.plugin)
            .arg("--service")
            .arg(&prefix)
            .arg("--memory-mb")
            .arg(spec.isolation.memory_mb.to_string())
            .arg("--contacts")
            .arg(spec.max_contacts.to_string())
            .arg("--obstacles")
            .arg(spec.max_obstacles.to_string());
        for b in &spec.input_bytes {
            cmd.arg("--input-bytes").arg(b.to_string());
        }
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        let memory = (spec.isolation.memory_mb * 1024.0 * 1024.0) as libc::rlim_t;
        // SAFETY: the closure runs between fork and exec and calls only
        // async-signal-safe functions (setpgid, prctl, getppid, setrlimit,
        // _exit) on values captured by copy.
        unsafe {
            cmd.pre_exec(move || limit_child(pid as libc::pid_t, memory));
        }
        let mut child = launch(cmd).map_err(|e| start(format!("{}: {e}", host.display())))?;
        let mut process = HostProcess {
            pid: child.id() as i32,
            reaped: false,
        };
        let died = |process: &mut HostProcess, what: &str| {
            process.kill();
            let how = match process.reap() {
                Some(ProcessFault::Signal { signal, .. }) => {
                    format!(
                        "was killed by {} {what}",
                        priostack_engine::host::isolated::signal_name(signal)
                    )
                }
                Some(ProcessFault::Exited { code, .. }) => {
                    format!("exited with status {code} {what}")
                }
                _ => format!("ended {what}"),
            };
            SpawnError::Died(how)
        };
        if let Some(mut stdin) = child.stdin.take()
            && stdin.write_all(spec.stack_text.as_bytes()).is_err()
        {
            return Err(died(&mut process, "before reading its stack"));
        }
        let Some(mut stdout) = child.stdout.take() else {
            return Err(died(&mut process, "without a stdout"));
        };
        let line = match read_line(&mut stdout, START_TIMEOUT) {
            Ok(Some(line)) => line,
            Ok(None) => return Err(died(&mut process, "while starting its plugin")),
            Err(e) => return Err(died(&mut process, &e)),
        };
        if let Some(message) = line.strip_prefix("error ") {
            process.reap();
            return Err(SpawnError::Refused(message.to_owned()));
        }
        let Some((max_rows, form, name, version)) = parse_ready(&line) else {
            return Err(died(&mut process, &format!("after answering `{line}`")));
        };
        shape.max_rows = max_rows;
        let response =
            match Iox2Subscriber::open(&node, &services.response, shape.response_max(), 2) {
                Ok(r) => r,
                Err(e) => {
                    process.kill();
                    process.reap();
                    return Err(start(e.to_string()));
                }
            };
        let mut conn = Connection {
            process,
            serial: 0,
            request,
            response,
            wake,
            _wake_service: wake_service,
            _node: node,
            identity: PluginIdentity {
                name,
                version,
                path: spec.plugin.clone(),
            },
            form,
            shape,
        };
        // The first exchange maps segments on both sides (milliseconds):
        // done here, not in the first cycle's deadline.
        match conn.exchange(Kind::Ping, START_TIMEOUT) {
            Ok(()) => Ok(conn),
            Err(_) => Err(died(
                &mut conn.process,
                "before answering its first request",
            )),
        }
    }

    /// Send a `kind` request without context and wait up to `timeout` for
    /// its answer.
    fn exchange(&mut self, kind: Kind, timeout: Duration) -> Result<(), IsolatedFault> {
        self.send(kind, None)?;
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            match self.poll() {
                Ok(Some(r)) if r.outcome == Outcome::Ok => return Ok(()),
                Ok(Some(r)) => {
                    return Err(IsolatedFault::Plugin {
                        status: r.header.status,
                    });
                }
                Ok(None) => std::thread::sleep(Duration::from_micros(100)),
                Err(f) => return Err(f),
            }
        }
        Err(IsolatedFault::Process(ProcessFault::Deadline {
            waited_us: timeout.as_micros().min(u32::MAX as u128) as u32,
        }))
    }

    /// Send a request of `kind` with this cycle's context (`None` for a
    /// reset or shutdown) and ring the doorbell.
    fn send(&mut self, kind: Kind, ctx: Option<&CallContext<'_>>) -> Result<(), IsolatedFault> {
        self.serial += 1;
        let serial = self.serial;
        let shape = self.shape;
        let len = ctx.map_or(std::mem::size_of::<RequestHeader>(), request_len);
        if len > shape.request_max() {
            // More contacts or bytes than the shape allows: a sizing bug.
            return Err(IsolatedFault::Process(ProcessFault::Protocol));
        }
        let mut ok = true;
        self.request
            .publish_with(len, &mut |buf: &mut [u8]| {
                ok = write_request(buf, kind, serial, ctx);
            })
            .map_err(|_| IsolatedFault::Process(ProcessFault::Protocol))?;
        if !ok {
            return Err(IsolatedFault::Process(ProcessFault::Protocol));
        }
        self.wake
            .notify()
            .map_err(|_| IsolatedFault::Process(ProcessFault::Protocol))?;
        Ok(())
    }

    /// The answer to the last request, if it has arrived. `Err` for a
    /// response that is not one.
    fn poll(&mut self) -> Result<Option<Response<'_>>, IsolatedFault> {
        let garbage = IsolatedFault::Process(ProcessFault::Protocol);
        match self.response.poll() {
            Ok(true) => {}
            Ok(false) => return Ok(None),
            Err(_) => return Err(garbage),
        }
        let Some(raw) = self.response.current() else {
            return Ok(None);
        };
        let r = Response::parse(raw, self.shape.dof, self.shape.max_rows).ok_or(garbage)?;
        if r.header.serial == self.serial {
            Ok(Some(r))
        } else if r.header.serial < self.serial {
            // An answer to a request given up on.
            Ok(None)
        } else {
            Err(garbage)
        }
    }

    /// Ask the host to exit, give it [`SHUTDOWN_GRACE`], then kill it.
    fn shutdown(&mut self) {
        if !self.process.reaped && self.send(Kind::Shutdown, None).is_ok() {
            let until = Instant::now() + SHUTDOWN_GRACE;
            while Instant::now() < until && self.process.try_reap().is_none() {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

impl Drop for Connection {
    fn drop(&mut self) {
        self.process.kill();
        self.process.reap();
    }
}

/// Between fork and exec in the host: its own process group, death with
/// the controller, no new privileges, the address-space limit, no core
/// dumps.
fn limit_child(parent: libc::pid_t, memory: libc::rlim_t) -> std::io::Result<()> {
    // SAFETY: async-signal-safe calls with plain values (see pre_exec).
    unsafe {
        libc::setpgid(0, 0);
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
        if libc::getppid() != parent {
            // The controller died before the death signal was armed.
            libc::_exit(1);
        }
        if libc::prctl(libc::PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        let limit = |resource, value| {
            let l = libc::rlimit {
                rlim_cur: value,
                rlim_max: value,
            };
            libc::setrlimit(resource, &l)
        };
        if limit(libc::RLIMIT_AS, memory) != 0 || limit(libc::RLIMIT_CORE, 0) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

type LaunchJob = (Command, mpsc::Sender<std::io::Result<std::process::Child>>);

/// Fork and exec `cmd` on the launcher thread (see the module docs).
fn launch(cmd: Command) -> std::io::Result<std::process::Child> {
    static LAUNCHER: OnceLock<Mutex<mpsc::Sender<LaunchJob>>> = OnceLock::new();
    let jobs = LAUNCHER.get_or_init(|| {
        let (tx, rx) = mpsc::channel::<LaunchJob>();
        std::thread::Builder::new()
            .name("priostack-launcher".into())
            .spawn(move || {
                for (mut cmd, reply) in rx {
                    let _ = reply.send(cmd.spawn());
                }
            })
            .expect("the launcher thread starts");
        Mutex::new(tx)
    });
    let (tx, rx) = mpsc::channel();
    let gone = || std::io::Error::other("the launcher thread is gone");
    jobs.lock()
        .map_err(|_| gone())?
        .send((cmd, tx))
        .map_err(|_| gone())?;
    rx.recv().map_err(|_| gone())?
}

/// One line from `out` within `timeout`; `None` at end of file.
fn read_line(
    out: &mut std::process::ChildStdout,
    timeout: Duration,
) -> Result<Option<String>, String> {
    let until = Instant::now() + timeout;
    let mut line = Vec::new();
    let mut buf = [0u8; 256];
    loop {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(format!(
                "after {timeout:?} without finishing start-up (killed)"
            ));
        }
        let mut fd = libc::pollfd {
            fd: out.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        let r = unsafe { libc::poll(&mut fd, 1, left.as_millis().min(1000) as i32) };
        if r <= 0 {
            continue;
        }
        let n = out.read(&mut buf).map_err(|e| e.to_string())?;
        if n == 0 {
            return Ok(None);
        }
        line.extend_from_slice(&buf[..n]);
        if let Some(end) = line.iter().position(|&b| b == b'\n') {
            line.truncate(end);
            return Ok(Some(String::from_utf8_lossy(&line).into_owned()));
        }
    }
}

/// `ready <max_rows> <form> <name>\t<version>`.
fn parse_ready(line: &str) -> Option<(usize, Form, String, String)> {
    let rest = line.strip_prefix("ready ")?;
    let mut parts = rest.splitn(3, ' ');
    let max_rows = parts.next()?.parse().ok()?;
    let form = Form::from_code(parts.next()?.parse().ok()?)?;
    let (name, version) = parts.next()?.split_once('\t')?;
    Some((max_rows, form, name.to_owned(), version.to_owned()))
}

/// Bytes of the request carrying `ctx`.
fn request_len(ctx: &CallContext<'_>) -> usize {
    let mut len = std::mem::size_of::<RequestHeader>()
        + pad8(8 * ctx.q.len())
        + pad8(8 * ctx.qd.len())
        + 96 * ctx.frames.len()
        + 64 * ctx.contacts.len()
        + 88 * ctx.obstacles.len()
        + 40 * ctx.inputs.len();
    for i in ctx.inputs {
        len += pad8(i.bytes.len);
    }
    len
}

/// Write a request into `buf` (of [`request_len`] bytes); false if it
/// does not fit.
fn write_request(buf: &mut [u8], kind: Kind, serial: u64, ctx: Option<&CallContext<'_>>) -> bool {
    let mut w = Writer::new(buf);
    let Some(c) = ctx else {
        return w.put(&[RequestHeader {
            magic: MAGIC,
            kind: kind as u32,
            serial,
            ..Default::default()
        }]);
    };
    let header = RequestHeader {
        magic: MAGIC,
        kind: kind as u32,
        serial,
        cycle: c.cycle,
        time: c.time,
        dt: c.dt,
        dof: c.q.len() as u32,
        links: c.frames.len() as u32,
        contacts: c.contacts.len() as u32,
        obstacles: c.obstacles.len() as u32,
        inputs: c.inputs.len() as u32,
        reserved: 0,
    };
    let mut ok = w.put(&[header])
        && w.put(c.q)
        && w.put(c.qd)
        && w.put(c.frames)
        && w.put(c.contacts)
        && w.put(c.obstacles);
    let mut offset = w.len() + 40 * c.inputs.len();
    for i in c.inputs {
        ok = ok
            && w.put(&[InputHeader {
                kind: i.kind,
                fresh: i.fresh,
                sequence: i.sequence,
                stamp_ns: i.stamp_ns,
                offset: offset as u64,
                len: i.bytes.len as u64,
            }]);
        offset += pad8(i.bytes.len);
    }
    for i in c.inputs {
        let bytes = if i.bytes.len == 0 {
            &[][..]
        } else {
            // SAFETY: the runtime lends `len` bytes of a live sample for the call.
            unsafe { std::slice::from_raw_parts(i.bytes.ptr, i.bytes.len) }
        };
        ok = ok && w.put_bytes(bytes);
    }
    ok
}

/// An isolated task: its current host process, and its restarts.
pub struct IsolatedProcess {
    spec: Arc<SpawnSpec>,
    host: PathBuf,
    conn: Option<Connection>,
    identity: PluginIdentity,
    form: Form,
    max_rows: usize,
    deadline: Duration,
    dispatched: Option<Instant>,
    /// What ended the last process, while there is none.
    lost: Option<ProcessFault>,
    restarts_left: u32,
    generation: u32,
    restart: Option<mpsc::Receiver<Result<Connection, SpawnError>>>,
    /// Killed processes not yet reaped (reaped off the cycle's way).
    graveyard: Vec<Connection>,
}

impl IsolatedProcess {
    fn new(spec: Arc<SpawnSpec>, host: PathBuf, conn: Connection) -> IsolatedProcess {
        let restarts = spec.isolation.restart;
        IsolatedProcess {
            identity: conn.identity.clone(),
            form: conn.form,
            max_rows: conn.shape.max_rows,
            deadline: Duration::from_secs_f64(spec.isolation.deadline_ms * 1e-3),
            dispatched: None,
            lost: None,
            restarts_left: restarts,
            generation: 0,
            restart: None,
            graveyard: Vec::with_capacity(restarts as usize + 1),
            conn: Some(conn),
            spec,
            host,
        }
    }

    fn lost(&mut self, f: ProcessFault) -> IsolatedFault {
        self.lost = Some(f);
        IsolatedFault::Process(f)
    }

    /// Copy a checked `Ok` response into the runtime's buffers.
    fn accept(r: &Response<'_>, out: &mut PsTaskOutput) -> Result<(), IsolatedFault> {
        let rows = r.header.rows as usize;
        let dof = r.gradient.len();
        let j = &out.jacobian;
        if rows > j.rows || j.cols != dof || j.row_stride != dof || j.col_stride != 1 {
            return Err(IsolatedFault::Output(OutputFault::TooManyRows));
        }
        // SAFETY: `out` views the runtime's OutputBuffers of `j.rows` rows
        // of `dof` (PsTaskOutput::over): each copy below stays inside its
        // buffer (rows <= j.rows), and the response is another mapping.
        unsafe {
            std::ptr::copy_nonoverlapping(r.jacobian.as_ptr(), j.ptr, rows * dof);
            std::ptr::copy_nonoverlapping(r.reference.as_ptr(), out.reference.ptr, rows);
            std::ptr::copy_nonoverlapping(r.gradient.as_ptr(), out.gradient.ptr, dof);
            std::ptr::copy_nonoverlapping(r.activation.as_ptr(), out.activation.ptr, rows);
        }
        out.rows = rows as u32;
        out.flags = r.header.flags;
        out.phase = r.header.phase;
        out.residual = r.header.residual;
        Ok(())
    }
}

impl IsolatedTask for IsolatedProcess {
    fn identity(&self) -> &PluginIdentity {
        &self.identity
    }

    fn max_rows(&self) -> usize {
        self.max_rows
    }

    fn form(&self) -> Form {
        self.form
    }

    fn dispatch(&mut self, ctx: &CallContext<'_>) -> Result<(), IsolatedFault> {
        let Some(conn) = &mut self.conn else {
            return Err(IsolatedFault::Process(
                self.lost.unwrap_or(ProcessFault::Restart),
            ));
        };
        if let Err(f) = conn.send(Kind::Update, Some(ctx)) {
            // A dead host cannot take requests: say how it died.
            let f = conn.process.try_reap().map_or(f, IsolatedFault::Process);
            if let IsolatedFault::Process(p) = f {
                self.lost = Some(p);
            }
            return Err(f);
        }
        self.dispatched = Some(Instant::now());
        Ok(())
    }

    fn collect(
        &mut self,
        out: &mut PsTaskOutput,
        message: &mut String,
    ) -> Result<(), IsolatedFault> {
        let Some(start) = self.dispatched.take() else {
            return Err(IsolatedFault::Process(ProcessFault::Protocol));
        };
        let deadline = self.deadline;
        let mut polls = 0u32;
        loop {
            let Some(conn) = &mut self.conn else {
                return Err(IsolatedFault::Process(ProcessFault::Protocol));
            };
            let late = start.elapsed() > deadline;
            // Looked at once more after the deadline: a controller that was
            // itself descheduled must not blame the host for it.
            match conn.poll() {
                Ok(Some(r)) => {
                    return match r.outcome {
                        Outcome::Ok => Self::accept(&r, out),
                        Outcome::PluginError => {
                            let m = r.message;
                            let text = match std::str::from_utf8(m) {
                                Ok(s) => s,
                                Err(e) => std::str::from_utf8(&m[..e.valid_up_to()]).unwrap_or(""),
                            };
                            keep_message(message, text);
                            Err(IsolatedFault::Plugin {
                                status: r.header.status,
                            })
                        }
                        Outcome::Overflow => Err(IsolatedFault::Output(OutputFault::Overflow)),
                        Outcome::TooManyRows => {
                            Err(IsolatedFault::Output(OutputFault::TooManyRows))
                        }
                        Outcome::Memory => {
                            let used_mb = r.header.used_mb;
                            Err(self.lost(ProcessFault::Memory { used_mb }))
                        }
                    };
                }
                Ok(None) => {}
                Err(f) => {
                    conn.process.kill();
                    if let IsolatedFault::Process(p) = f {
                        self.lost = Some(p);
                    }
                    return Err(f);
                }
            }
            if late {
                conn.process.kill();
                let waited_us = start.elapsed().as_micros().min(u32::MAX as u128) as u32;
                return Err(self.lost(ProcessFault::Deadline { waited_us }));
            }
            polls += 1;
            if polls.is_multiple_of(POLLS_PER_LIVENESS_CHECK)
                && let Some(f) = conn.process.try_reap()
            {
                return Err(self.lost(f));
            }
            if start.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }

    fn fail(&mut self) {
        self.dispatched = None;
        if let Some(conn) = self.conn.take() {
            conn.process.kill();
            self.graveyard.push(conn);
        }
        if self.restarts_left == 0 || self.restart.is_some() {
            return;
        }
        self.restarts_left -= 1;
        self.generation += 1;
        let (tx, rx) = mpsc::channel();
        let (spec, host, generation) = (Arc::clone(&self.spec), self.host.clone(), self.generation);
        // Starting a process takes milliseconds: never on the cycle.
        let started = std::thread::Builder::new()
            .name("priostack-restart".into())
            .spawn(move || {
                let _ = tx.send(Connection::start(&spec, &host, generation));
            });
        if started.is_ok() {
            self.restart = Some(rx);
        }
    }

    fn poll_restart(&mut self) -> RestartState {
        self.graveyard.retain_mut(|c| {
            c.process.try_reap();
            !c.process.reaped
        });
        let Some(rx) = &self.restart else {
            return RestartState::None;
        };
        let state = match rx.try_recv() {
            Err(mpsc::TryRecvError::Empty) => return RestartState::Pending,
            Err(mpsc::TryRecvError::Disconnected) => RestartState::Failed,
            Ok(Err(e)) => {
                eprintln!("task `{}`: restart failed: {e}", self.spec.task_name);
                RestartState::Failed
            }
            Ok(Ok(conn)) if conn.form != self.form || conn.shape.max_rows > self.max_rows => {
                eprintln!(
                    "task `{}`: restart refused: the restarted plugin reports another shape",
                    self.spec.task_name
                );
                RestartState::Failed
            }
            Ok(Ok(conn)) => {
                self.conn = Some(conn);
                self.lost = None;
                RestartState::Ready
            }
        };
        self.restart = None;
        if state == RestartState::Failed {
            self.lost = Some(ProcessFault::Restart);
        }
        state
    }

    fn reset(&mut self) -> Result<(), IsolatedFault> {
        let Some(conn) = &mut self.conn else {
            return Err(IsolatedFault::Process(
                self.lost.unwrap_or(ProcessFault::Restart),
            ));
        };
        conn.exchange(Kind::Reset, RESET_TIMEOUT)
    }
}

impl Drop for IsolatedProcess {
    fn drop(&mut self) {
        if let Some(conn) = &mut self.conn {
            conn.shutdown();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ready_lines_parse_and_others_do_not() {
        let (rows, form, name, version) =
            parse_ready("ready 3 0 my plugin\t1.2.3").expect("a ready line");
        assert_eq!((rows, form), (3, Form::Reference));
        assert_eq!((name.as_str(), version.as_str()), ("my plugin", "1.2.3"));
        for bad in [
            "ready",
            "ready x 0 a\tb",
            "ready 3 9 a\tb",
            "ready 3 0 no-tab",
            "error x",
        ] {
            assert!(parse_ready(bad).is_none(), "{bad}");
        }
    }
}
