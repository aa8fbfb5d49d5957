//! The plugin host's side: one task's plugin, loaded and created in this
//! process, called once per request.
//!
//! Start-up reads the stack text on stdin (exactly what the controller
//! loaded), builds the robot model, loads the plugin and creates the task,
//! opens the iceoryx2 ports the controller created, and prints one line on
//! stdout: `ready <max_rows> <form> <name>\t<version>` or `error <message>`.
//! Then it serves requests until told to shut down or until the controller
//! is gone. Every context pointer the plugin gets points into the request
//! sample, which this process maps read-only: a plugin that writes through
//! its `const` inputs dies of SIGSEGV here, not in the controller.

use crate::protocol::{
    InputHeader, Kind, MAGIC, MESSAGE_MAX, Outcome, Request, ResponseHeader, Services, Shape,
    Writer, pad8,
};
use priostack_abi::PsInput;
use priostack_engine::config::Stack;
use priostack_engine::host::call::{CallContext, JacobianService, OutputBuffers};
use priostack_engine::host::{Plugin, TaskInstance};
use priostack_engine::io::{Publisher, Subscriber};
use priostack_engine::robot::{Kinematics, RobotModel};
use priostack_iceoryx2::{Iox2Node, Iox2Publisher, Iox2Subscriber, Svc};
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

/// What the controller tells a plugin host on its command line.
#[derive(Clone, Debug)]
pub struct HostArgs {
    /// The stack file (relative paths in it are relative to it).
    pub stack: PathBuf,
    /// The task's index in `[[task]]`.
    pub task: usize,
    /// The plugin library.
    pub plugin: PathBuf,
    /// The prefix of the iceoryx2 services (see [`Services::under`]).
    pub service: String,
    /// The address-space limit the controller set, MiB (for the leak check).
    pub memory_mb: f64,
    /// Most contacts in a request.
    pub contacts: usize,
    /// Most obstacles in a request.
    pub obstacles: usize,
    /// Largest payload of each used input, bytes.
    pub input_bytes: Vec<usize>,
}

/// Exit status after a start-up failure (reported on stdout first).
pub const EXIT_START: i32 = 2;
/// Exit status after a request that was not one (the controller's memory,
/// or ours, is not what it should be).
pub const EXIT_PROTOCOL: i32 = 4;

/// Share of `memory_mb` in use that counts as a leak.
const LEAK_SHARE: f64 = 0.9;
/// Updates between two looks at the address space in use.
const MEMORY_CHECK_EVERY: u64 = 16;

/// Run the host: start up, then serve until shutdown. Returns the exit code.
pub fn serve(args: &HostArgs, stack_text: &str) -> i32 {
    // The status line goes to the controller alone: what the plugin prints
    // (at create or later) goes to stderr, and a plugin that prints a lot
    // cannot fill a pipe nobody reads.
    let mut status = take_stdout();
    let mut host = match Host::start(args, stack_text) {
        Ok(h) => h,
        Err(message) => {
            // One line: the controller puts it in its error.
            let _ = writeln!(status, "error {}", message.replace('\n', " "));
            return EXIT_START;
        }
    };
    let instance = &host.worker.instance;
    let (name, version) = (instance.plugin().name(), instance.plugin().version());
    let ready = writeln!(
        status,
        "ready {} {} {name}\t{version}",
        instance.max_rows(),
        instance.form().code()
    );
    if ready.and_then(|()| status.flush()).is_err() {
        return EXIT_START;
    }
    drop(status);
    host.run()
}

/// The original stdout as a file; stdout itself now writes to stderr.
fn take_stdout() -> Box<dyn Write> {
    // SAFETY: dup/dup2 on the standard descriptors; the duplicate is owned
    // by the File alone.
    unsafe {
        let saved = libc::dup(1);
        if saved < 0 || libc::dup2(2, 1) < 0 {
            return Box::new(std::io::stdout());
        }
        Box::new(<std::fs::File as std::os::fd::FromRawFd>::from_raw_fd(
            saved,
        ))
    }
}

struct Host {
    worker: Worker,
    request: Iox2Subscriber,
    wake: iceoryx2::port::listener::Listener<Svc>,
    _wake_service: iceoryx2::service::port_factory::event::PortFactory<Svc>,
    _node: Iox2Node,
    last_serial: u64,
    parent: i32,
}

/// What answers a request (apart from the port the request is read on).
struct Worker {
    model: RobotModel,
    kin: Kinematics,
    instance: TaskInstance,
    buffers: OutputBuffers,
    names: Vec<String>,
    inputs: Vec<PsInput>,
    response: Iox2Publisher,
    updates: u64,
    memory_limit_bytes: f64,
    statm: Option<std::fs::File>,
    page: u64,
}

impl Host {
    fn start(args: &HostArgs, text: &str) -> Result<Host, String> {
        let stack = Stack::from_str(text, &args.stack).map_err(|e| e.to_string())?;
        let task = stack
            .tasks
            .get(args.task)
            .ok_or_else(|| format!("the stack has no task #{}", args.task))?;
        let model =
            RobotModel::from_urdf_file(&stack.robot.urdf, &stack.robot.base, &stack.robot.tip)
                .map_err(|e| e.to_string())?;
        let plugin = Plugin::load(&args.plugin).map_err(|e| e.to_string())?;
        let instance =
            TaskInstance::create_for(plugin, &model, &stack, task).map_err(|e| e.to_string())?;
        let shape = Shape {
            dof: model.dof(),
            links: model.link_names().len(),
            contacts: args.contacts,
            obstacles: args.obstacles,
            inputs: args.input_bytes.len(),
            input_bytes: args.input_bytes.iter().map(|&b| pad8(b)).sum(),
            max_rows: instance.max_rows(),
        };
        let services = Services::under(&args.service);
        let node = Iox2Node::new(&format!("priostack-plugin-host-{}", std::process::id()))
            .map_err(|e| e.to_string())?;
        let request = Iox2Subscriber::open(&node, &services.request, shape.request_max(), 1)
            .map_err(|e| e.to_string())?;
        let response = Iox2Publisher::open(&node, &services.response, shape.response_max())
            .map_err(|e| e.to_string())?;
        let wake_name =
            iceoryx2::prelude::ServiceName::new(&services.wake).map_err(|e| format!("{e:?}"))?;
        let wake_service = node
            .node()
            .service_builder(&wake_name)
            .event()
            .open_or_create()
            .map_err(|e| format!("iceoryx2 event `{}`: {e:?}", services.wake))?;
        let wake = wake_service
            .listener_builder()
            .create()
            .map_err(|e| format!("iceoryx2 listener `{}`: {e:?}", services.wake))?;
        // SAFETY: sysconf and getppid have no preconditions.
        let (page, parent) = unsafe { (libc::sysconf(libc::_SC_PAGESIZE), libc::getppid()) };
        Ok(Host {
            worker: Worker {
                kin: Kinematics::new(&model),
                buffers: OutputBuffers::new(instance.max_rows(), model.dof()),
                names: task.uses.clone(),
                inputs: Vec::with_capacity(task.uses.len()),
                model,
                instance,
                response,
                updates: 0,
                memory_limit_bytes: args.memory_mb * 1024.0 * 1024.0,
                statm: std::fs::File::open("/proc/self/statm").ok(),
                page: page.max(1) as u64,
            },
            request,
            wake,
            _wake_service: wake_service,
            _node: node,
            last_serial: 0,
            parent,
        })
    }

    fn run(&mut self) -> i32 {
        loop {
            // The timeout only bounds how long a vanished controller goes
            // unnoticed (its death also sends us SIGKILL, see parent.rs).
            let _ = self.wake.timed_wait(|_| {}, Duration::from_millis(500));
            // SAFETY: getppid has no preconditions.
            if unsafe { libc::getppid() } != self.parent {
                return 0;
            }
            loop {
                match self.request.poll() {
                    Ok(true) => {}
                    Ok(false) => break,
                    Err(_) => return EXIT_PROTOCOL,
                }
                let Some(raw) = self.request.current() else {
                    break;
                };
                let Some(req) = Request::parse(raw) else {
                    return EXIT_PROTOCOL;
                };
                if req.header.serial <= self.last_serial {
                    continue;
                }
                self.last_serial = req.header.serial;
                let serial = req.header.serial;
                match req.kind {
                    Kind::Shutdown => return 0,
                    Kind::Reset | Kind::Ping => {
                        let w = &mut self.worker;
                        let result = match req.kind {
                            Kind::Reset => w
                                .instance
                                .reset()
                                .map_err(|e| (e.status, truncate(e.message.as_bytes()).to_owned())),
                            _ => Ok(()),
                        };
                        let (outcome, status, message) = match &result {
                            Ok(()) => (Outcome::Ok, 0, &[][..]),
                            Err((s, m)) => (Outcome::PluginError, *s, m.as_slice()),
                        };
                        let header = ResponseHeader {
                            magic: MAGIC,
                            outcome: outcome as u32,
                            serial,
                            status,
                            message_len: message.len() as u32,
                            ..Default::default()
                        };
                        if w.send(header, 0, message).is_err() {
                            return EXIT_PROTOCOL;
                        }
                    }
                    Kind::Update => {
                        let w = &mut self.worker;
                        if req.q.len() != w.model.dof()
                            || req.frames.len() != w.model.link_names().len()
                            || req.inputs.len() != w.names.len()
                        {
                            return EXIT_PROTOCOL;
                        }
                        if w.update(&req).is_err() {
                            return EXIT_PROTOCOL;
                        }
                    }
                }
            }
        }
    }
}

impl Worker {
    /// One `update`, answered.
    fn update(&mut self, req: &Request<'_>) -> Result<(), ()> {
        self.kin.update(&self.model, req.q);
        self.inputs.clear();
        for (h, name) in req.inputs.iter().zip(&self.names) {
            self.inputs.push(ps_input(name, h, req.input_bytes(h)));
        }
        let jacobian = JacobianService::new(&self.model, &self.kin);
        let ctx = CallContext {
            time: req.header.time,
            dt: req.header.dt,
            cycle: req.header.cycle,
            q: req.q,
            qd: req.qd,
            frames: req.frames,
            jacobian: &jacobian,
            contacts: req.contacts,
            obstacles: req.obstacles,
            inputs: &self.inputs,
        }
        .to_abi();
        let mut out = self.buffers.output();
        let mut message = [0u8; MESSAGE_MAX];
        let mut message_len = 0;
        let result = self.instance.update(&ctx, &mut out).map_err(|e| {
            let m = truncate(e.message.as_bytes());
            message[..m.len()].copy_from_slice(m);
            message_len = m.len();
            e.status
        });
        self.updates += 1;
        let mut header = ResponseHeader {
            magic: MAGIC,
            outcome: Outcome::Ok as u32,
            serial: req.header.serial,
            rows: out.rows,
            flags: out.flags,
            phase: out.phase,
            residual: out.residual,
            ..Default::default()
        };
        let mut rows = out.rows as usize;
        if let Err(status) = result {
            header.outcome = Outcome::PluginError as u32;
            header.status = status;
            rows = 0;
        } else if !self.buffers.guards_intact() {
            header.outcome = Outcome::Overflow as u32;
            rows = 0;
        } else if rows > self.instance.max_rows() {
            header.outcome = Outcome::TooManyRows as u32;
            rows = 0;
        } else if let Some(used) = self.leaking() {
            header.outcome = Outcome::Memory as u32;
            header.used_mb = (used / (1024 * 1024)) as u32;
            rows = 0;
        }
        header.rows = rows as u32;
        header.message_len = message_len as u32;
        self.send(header, rows, &message[..message_len])
    }

    /// The address space in use when it is past the leak share of the
    /// limit (looked at every [`MEMORY_CHECK_EVERY`] updates).
    fn leaking(&mut self) -> Option<u64> {
        if !self.updates.is_multiple_of(MEMORY_CHECK_EVERY) {
            return None;
        }
        let file = self.statm.as_ref()?;
        let mut buf = [0u8; 64];
        let n = std::os::unix::fs::FileExt::read_at(file, &mut buf, 0).ok()?;
        let text = std::str::from_utf8(&buf[..n]).ok()?;
        let pages: u64 = text.split_ascii_whitespace().next()?.parse().ok()?;
        let used = pages * self.page;
        (used as f64 > LEAK_SHARE * self.memory_limit_bytes).then_some(used)
    }

    fn send(&mut self, header: ResponseHeader, rows: usize, message: &[u8]) -> Result<(), ()> {
        let dof = self.model.dof();
        let buffers = &self.buffers;
        let len = pad8(
            std::mem::size_of::<ResponseHeader>()
                + 8 * (rows * dof + 2 * rows + dof)
                + message.len(),
        );
        let mut ok = true;
        self.response
            .send_with(len, &mut |buf: &mut [u8]| {
                let mut w = Writer::new(buf);
                ok = w.put(&[header])
                    && w.put(buffers.jacobian(rows))
                    && w.put(buffers.reference(rows))
                    && w.put(buffers.gradient())
                    && w.put(buffers.activation(rows))
                    && w.put_bytes(message);
            })
            .map_err(|_| ())?;
        ok.then_some(()).ok_or(())
    }
}

/// At most [`MESSAGE_MAX`] bytes of `m`.
fn truncate(m: &[u8]) -> &[u8] {
    &m[..m.len().min(MESSAGE_MAX)]
}

fn ps_input(name: &str, h: &InputHeader, bytes: &[u8]) -> PsInput {
    PsInput {
        name: priostack_abi::PsStr::new(name),
        kind: h.kind,
        fresh: h.fresh,
        sequence: h.sequence,
        stamp_ns: h.stamp_ns,
        bytes: priostack_abi::PsBytes {
            ptr: bytes.as_ptr(),
            len: bytes.len(),
        },
    }
}
