//! The stall watchdog: a thread that notices a cycle that does not finish
//! (an in-process plugin stuck in an infinite loop, a deadlock), brakes the
//! robot itself, names the task that was running, and hands over to the
//! program (which ends the process: nothing else can get the control thread
//! back).
//!
//! It reads the runtime's [`CycleProbe`] every quarter of its deadline. A
//! stall is declared only when the same step is still running after the
//! deadline *and* the watchdog has looked at least three times without
//! progress (the first step, which maps segments and pages, gets at least a
//! second): a whole machine that was descheduled for a while (a shared VM)
//! wakes both threads together and the cycle moves on before the third look.
//!
//! Braking: from the last command the runtime computed, decelerating within
//! the joint acceleration limits with the direction kept (the robot side's
//! [`CommandWatchdog`] rule), published at the loop's rate with the
//! safe-stop flag until zero, then zero a few more times.

use crate::cycle::{CommandWatchdog, CycleProbe, Names, Runtime};
use crate::io::Publisher;
use crate::wire::{self, AlignedBuf, COMMAND_FLAG_STOPPING, Stamper};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// Looks without progress before a stall is declared.
const LOOKS: u32 = 3;

/// The least deadline of the first step, which maps the transports'
/// segments and touches its buffers' pages for the first time.
const FIRST_STEP: Duration = Duration::from_secs(1);

/// Zero commands published after the braking ramp reached zero.
const FINAL_ZEROS: u32 = 20;

/// A stalled cycle, as the watchdog found it.
#[derive(Clone, Debug, PartialEq)]
pub struct Stall {
    /// Steps finished before the stall.
    pub steps: u64,
    /// How long the stalled step had been running.
    pub running: Duration,
    /// The task that was running, if one was.
    pub task: Option<usize>,
    /// Braking commands published.
    pub braking_commands: u32,
    /// For people: how long, which task and plugin.
    pub description: String,
}

/// Where the watchdog publishes its braking commands.
pub struct Brake {
    /// A second publisher on the command topic (the loop's own is held by
    /// the stalled thread).
    pub publisher: Box<dyn Publisher>,
    /// Joint acceleration limits, rad/s².
    pub qdd_max: Vec<f64>,
    /// Publishing period, s.
    pub dt: f64,
}

/// What to do once a stall is declared (called once, on the watchdog thread).
pub type OnStall = Box<dyn FnOnce(&Stall) + Send>;

/// A running stall watchdog; stops (and joins its thread) when dropped.
pub struct StallWatchdog {
    done: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl StallWatchdog {
    /// Watch `runtime`'s cycles: a step running longer than `deadline` is a
    /// stall; then `brake` (if any) is applied and `on_stall` called, on the
    /// watchdog's thread. The runtime's probe outlives stack swaps, so one
    /// watchdog serves a whole run.
    pub fn start(
        runtime: &Runtime,
        deadline: Duration,
        brake: Option<Brake>,
        on_stall: OnStall,
    ) -> std::io::Result<StallWatchdog> {
        let probe = runtime.probe();
        let names = Names::of(runtime);
        let done = Arc::new(AtomicBool::new(false));
        let stop = Arc::clone(&done);
        let look = (deadline / 4).clamp(Duration::from_millis(1), Duration::from_millis(250));
        let thread = std::thread::Builder::new()
            .name("priostack-stall-watchdog".into())
            .spawn(move || {
                if let Some(mut stall) = watch(&probe, deadline, look, &stop) {
                    stall.description = describe(&stall, &names);
                    if let Some(b) = brake {
                        stall.braking_commands = apply(b, &probe);
                    }
                    on_stall(&stall);
                }
            })?;
        Ok(StallWatchdog {
            done,
            thread: Some(thread),
        })
    }
}

impl Drop for StallWatchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Look every `look` until a stall (or `done`).
fn watch(
    probe: &CycleProbe,
    deadline: Duration,
    look: Duration,
    done: &AtomicBool,
) -> Option<Stall> {
    let mut last_steps = u64::MAX;
    let mut still = 0u32;
    while !done.load(Ordering::SeqCst) {
        std::thread::sleep(look);
        let r = probe.read();
        let Some(running) = r.running_ns.map(Duration::from_nanos) else {
            still = 0;
            last_steps = r.steps;
            continue;
        };
        if r.steps == last_steps {
            still += 1;
        } else {
            still = 1;
            last_steps = r.steps;
        }
        let limit = if r.steps == 0 {
            deadline.max(FIRST_STEP)
        } else {
            deadline
        };
        if still >= LOOKS && running >= limit {
            return Some(Stall {
                steps: r.steps,
                running,
                task: r.task,
                braking_commands: 0,
                description: String::new(),
            });
        }
    }
    None
}

fn describe(stall: &Stall, names: &Names) -> String {
    let what = match stall.task.and_then(|t| names.tasks.get(t)) {
        Some((t, p, v)) => format!("in task `{t}` (plugin {p} {v})"),
        None => match stall.task {
            Some(t) => format!("in task #{t}"),
            None => "outside any task".into(),
        },
    };
    format!(
        "cycle {} stalled {what}: running for {:.0} ms",
        stall.steps + 1,
        stall.running.as_secs_f64() * 1e3
    )
}

/// Brake from the probe's last command; returns the commands published.
fn apply(brake: Brake, probe: &CycleProbe) -> u32 {
    let Brake {
        mut publisher,
        qdd_max,
        dt,
    } = brake;
    let n = qdd_max.len();
    let mut last = vec![0.0; n];
    probe.command(&mut last);
    if !last.iter().all(|v| v.is_finite()) {
        last.fill(0.0);
    }
    // A watchdog that has already timed out: every output is one braking step.
    let mut ramp = CommandWatchdog::new(f64::MIN_POSITIVE, qdd_max);
    ramp.receive(0.0, &last);
    let mut stamper = Stamper::new(Stamper::fresh_id());
    let mut buf = AlignedBuf::with_capacity(wire::joint_command_len(n));
    let (mut sent, mut zeros) = (0u32, 0u32);
    let mut t = dt;
    while zeros < FINAL_ZEROS {
        let v = ramp.output(t, dt);
        if v.iter().all(|x| *x == 0.0) {
            zeros += 1;
        }
        if let Ok(len) =
            stamper.joint_command(buf.spare(), wire::now_ns(), v, COMMAND_FLAG_STOPPING)
            && publisher.publish(&buf.spare()[..len]).is_ok()
        {
            sent += 1;
        }
        t += dt;
        std::thread::sleep(Duration::from_secs_f64(dt));
    }
    sent
}
