//! `ControlLoop` driven the way a lab wires its own robot: in-memory ports
//! (the engine's local topics) for the joint state, a heartbeat input and
//! the command, and an injected clock (a test [`Trigger`]) that decides
//! every cycle's time, publish time and pacing verdict.

mod common;

use common::{READY, stack, temp_dir};
use priostack_engine::control::{
    ControlLoop, CycleView, Hook, LoopConfig, LoopEnd, LoopError, LoopSummary, Trigger,
};
use priostack_engine::cycle::{Fault, Runtime, Status, Tick};
use priostack_engine::io::local::{self, LocalPublisher, LocalSubscriber};
use priostack_engine::io::{InputPort, Publisher, Subscriber};
use priostack_engine::wire::{self, AlignedBuf, COMMAND_FLAG_STOPPING, Message, MsgType, Stamper};
use std::sync::{Arc, Mutex};

const QDD: [f64; 7] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];

fn runtime(name: &str) -> Runtime {
    stack(
        &temp_dir(name),
        r#"[inputs.joints]
transport = "iceoryx2"
topic = "test/joints"
kind = "joint_state"
max_age_ms = 50.0

[inputs.heartbeat]
transport = "iceoryx2"
topic = "test/heartbeat"
kind = "bytes"
max_age_ms = 10.0
on_stale = "stop"

[[task]]
name = "hold"
plugin = "faulty"
params = { fault = "none" }
"#,
    )
}

/// The injected clock: cycle `k` starts at `k` ms and publishes 0.25 ms
/// later; cycle `overrun_at` is reported late.
struct Scripted {
    shared: Arc<Mutex<ClockState>>,
}

#[derive(Default)]
struct ClockState {
    cycle: u64,
    publishing: bool,
    overrun_at: Option<u64>,
}

impl Trigger for Scripted {
    fn epoch_ns(&self) -> u64 {
        0
    }
    fn wait(&mut self, _state: &mut InputPort) -> Result<Tick, LoopError> {
        let mut s = self.shared.lock().unwrap();
        s.publishing = false;
        let overrun = s.overrun_at == Some(s.cycle);
        Ok(Tick {
            overrun,
            consecutive: u32::from(overrun),
        })
    }
    fn now(&self, _state: &InputPort) -> f64 {
        let mut s = self.shared.lock().unwrap();
        let t = s.cycle as f64 * 1e-3 + if s.publishing { 0.25e-3 } else { 0.0 };
        // The first call of a cycle is its start, the second its publish time.
        s.publishing = true;
        t
    }
    fn overruns(&self) -> u64 {
        let s = self.shared.lock().unwrap();
        u64::from(s.overrun_at.is_some_and(|k| k <= s.cycle))
    }
}

/// The test's "robot": publishes joint states and heartbeats, reads commands.
struct Robot {
    state: LocalPublisher,
    heartbeat: LocalPublisher,
    command: LocalSubscriber,
    stamper: Stamper,
    buf: AlignedBuf,
    q: [f64; 7],
}

impl Robot {
    fn publish(&mut self, time: f64, heartbeat: bool) {
        let ns = (time * 1e9).round() as u64;
        let n = self
            .stamper
            .joint_state(self.buf.spare(), ns, &self.q, &[0.0; 7])
            .unwrap();
        self.state.publish(&self.buf.spare()[..n]).unwrap();
        if heartbeat {
            let n = self.stamper.bytes(self.buf.spare(), ns, b"ok").unwrap();
            self.heartbeat.publish(&self.buf.spare()[..n]).unwrap();
        }
    }

    /// The newest command: (stamp, qdot, stopping flag).
    fn command(&mut self) -> (u64, Vec<f64>, bool) {
        assert!(self.command.poll().unwrap(), "a command per cycle");
        let (h, m) = wire::decode(self.command.current().unwrap(), MsgType::JointCommand).unwrap();
        let Message::JointCommand { qdot, flags } = m else {
            unreachable!()
        };
        (
            h.stamp_ns,
            qdot.to_vec(),
            flags & COMMAND_FLAG_STOPPING != 0,
        )
    }
}

fn wired(name: &str) -> (ControlLoop, Robot, Arc<Mutex<ClockState>>) {
    let rt = runtime(name);
    let dof = rt.model().dof();
    let (state, state_sub) = local::topic("test/joints", wire::joint_state_len(dof), 4);
    let (heartbeat, hb_sub) = local::topic("test/heartbeat", wire::bytes_len(64), 4);
    let (cmd_pub, command) = local::topic("test/command", wire::joint_command_len(dof), 64);
    let shared = Arc::new(Mutex::new(ClockState::default()));
    let (mut state_sub, mut hb_sub) = (Some(state_sub), Some(hb_sub));
    let subs: Vec<Box<dyn Subscriber>> = rt
        .input_names()
        .map(|name| -> Box<dyn Subscriber> {
            match name {
                "joints" => Box::new(state_sub.take().unwrap()),
                _ => Box::new(hb_sub.take().unwrap()),
            }
        })
        .collect();
    let lp = ControlLoop::new(
        rt,
        subs,
        Box::new(cmd_pub),
        Box::new(Scripted {
            shared: shared.clone(),
        }),
    )
    .unwrap();
    let robot = Robot {
        state,
        heartbeat,
        command,
        stamper: Stamper::new(7),
        buf: AlignedBuf::with_capacity(wire::joint_state_len(dof)),
        q: READY,
    };
    (lp, robot, shared)
}

#[test]
fn a_loop_with_in_memory_ports_counts_an_overrun_measures_ages_and_stops_on_a_stale_input() {
    let (lp, mut robot, clock) = wired("loop-stale");
    let mut lp = lp.with_config(LoopConfig {
        until_done: false,
        ..LoopConfig::default()
    });
    clock.lock().unwrap().overrun_at = Some(5);
    let mut prev = [0.0; 7];
    let mut end = None;
    for k in 0..200u64 {
        clock.lock().unwrap().cycle = k;
        // The heartbeat stops after cycle 49: stale 10 ms later.
        robot.publish(k as f64 * 1e-3, k < 50);
        let tick = lp.wait().unwrap();
        end = lp.cycle(tick).unwrap();
        let (stamp, qdot, stopping) = robot.command();
        assert_eq!(
            stamp,
            k * 1_000_000 + 250_000,
            "stamped at the publish time"
        );
        for i in 0..7 {
            assert!((qdot[i] - prev[i]).abs() <= QDD[i] * 1e-3 + 1e-12);
            robot.q[i] += qdot[i] * 1e-3;
        }
        prev.copy_from_slice(&qdot);
        let rt = lp.runtime();
        if k == 5 {
            assert_eq!(rt.faults().overruns, 1, "the injected overrun is counted");
            assert_eq!(rt.status(), Status::Running, "one overrun does not stop");
        }
        if k <= 58 {
            assert_eq!(rt.status(), Status::Running, "cycle {k}");
            assert!(!stopping);
        }
        if k >= 61 {
            assert_ne!(rt.status(), Status::Running, "stale since cycle 60");
            assert!(stopping, "the stopping flag is on the wire");
        }
        if end.is_some() {
            break;
        }
    }
    assert_eq!(end, Some(LoopEnd::Stopped));
    let rt = lp.runtime();
    let hb = rt.input_index("heartbeat").unwrap();
    assert!(
        matches!(rt.stop_reason(), Some(Fault::StaleInput { input, .. }) if input == hb),
        "{:?}",
        rt.stop_reason()
    );
    assert!(prev.iter().all(|v| *v == 0.0), "holds zero once stopped");
    let s = lp.summary(end.unwrap());
    assert_eq!(s.stats.overruns, 1);
    let ages: Vec<_> = s.ages().collect();
    let joints = ages.iter().find(|(n, _)| *n == "joints").unwrap().1;
    // Every joint state was stamped at its cycle's start: 0.25 ms old at publish.
    assert!((joints.p50_ms - 0.25).abs() < 0.01, "{joints:?}");
    assert!((joints.max_ms - 0.25).abs() < 0.01, "{joints:?}");
    let heartbeat = ages.iter().find(|(n, _)| *n == "heartbeat").unwrap().1;
    assert!(
        heartbeat.max_ms > 10.0,
        "the stale heartbeat's age grew: {heartbeat:?}"
    );
    assert_eq!(joints.count, s.cycles);
}

#[test]
fn consecutive_overruns_stop_the_robot() {
    let (lp, mut robot, clock) = wired("loop-overruns");
    let mut lp = lp.with_config(LoopConfig {
        until_done: false,
        max_cycles: Some(400),
        ..LoopConfig::default()
    });
    let max = lp.runtime().stack().limits.max_overruns;
    let mut stopped_at = None;
    for k in 0..400u64 {
        clock.lock().unwrap().cycle = k;
        robot.publish(k as f64 * 1e-3, true);
        let late = k >= 10;
        let tick = Tick {
            overrun: late,
            consecutive: if late { (k - 9) as u32 } else { 0 },
        };
        lp.wait().unwrap();
        let end = lp.cycle(tick).unwrap();
        robot.command();
        if stopped_at.is_none() && lp.runtime().status() != Status::Running {
            stopped_at = Some(k);
        }
        if end.is_some() {
            assert_eq!(end, Some(LoopEnd::Stopped));
            break;
        }
    }
    assert_eq!(stopped_at, Some(9 + u64::from(max)), "stops at the limit");
    assert!(matches!(
        lp.runtime().stop_reason(),
        Some(Fault::Overruns { consecutive, .. }) if consecutive == max
    ));
}

/// Sees every cycle and the end.
#[derive(Clone, Default)]
struct Counter(Arc<Mutex<(u64, u64, Option<LoopEnd>)>>);

impl Hook for Counter {
    fn before_cycle(&mut self, _runtime: &mut Runtime) {
        self.0.lock().unwrap().0 += 1;
    }
    fn after_cycle(&mut self, cycle: &CycleView<'_>) {
        assert_eq!(cycle.q.len(), 7);
        assert_eq!(cycle.samples.len(), 2);
        self.0.lock().unwrap().1 = cycle.stats.cycle.count();
    }
    fn finish(&mut self, summary: &LoopSummary) {
        self.0.lock().unwrap().2 = Some(summary.end);
    }
}

#[test]
fn a_stop_request_brakes_safely_and_hooks_see_everything() {
    let (lp, robot, clock) = wired("loop-stop");
    let counter = Counter::default();
    let mut lp = lp
        .with_config(LoopConfig {
            until_done: false,
            ..LoopConfig::default()
        })
        .with_hook(counter.clone());
    let stop = lp.stop_handle();
    // A robot thread would publish; here the trigger's clock advances and the
    // test publishes before each cycle from `run`'s own loop through a hook.
    struct Feed {
        robot: Robot,
        clock: Arc<Mutex<ClockState>>,
        stop: priostack_engine::control::StopHandle,
        k: u64,
    }
    impl Hook for Feed {
        fn before_cycle(&mut self, _rt: &mut Runtime) {
            self.clock.lock().unwrap().cycle = self.k;
            self.robot.publish(self.k as f64 * 1e-3, true);
            if self.k == 100 {
                self.stop.stop();
            }
            self.k += 1;
        }
    }
    lp.add_hook(Box::new(Feed {
        robot,
        clock,
        stop: stop.clone(),
        k: 0,
    }));
    let summary = lp.run().unwrap();
    assert_eq!(summary.end, LoopEnd::Requested);
    assert!(summary.cycles > 100);
    assert!(summary.command_final.iter().all(|v| *v == 0.0));
    assert!(matches!(lp.runtime().stop_reason(), Some(Fault::Requested)));
    let (before, after, end) = *counter.0.lock().unwrap();
    assert_eq!((before, after), (summary.cycles, summary.cycles));
    assert_eq!(end, Some(LoopEnd::Requested));
}

#[test]
fn wiring_errors_are_refused_with_a_reason() {
    let rt = runtime("loop-wiring");
    let (p, _s) = local::topic("x", 64, 1);
    let err = ControlLoop::new(
        rt,
        Vec::new(),
        Box::new(p),
        Box::new(Scripted {
            shared: Arc::default(),
        }),
    )
    .err()
    .unwrap();
    assert_eq!(
        err.to_string(),
        "the stack declares 2 inputs but 0 subscribers were given"
    );
    let (lp, _robot, _clock) = wired("loop-nostate");
    let mut lp = lp;
    let err = lp
        .wait_for_state(std::time::Duration::from_millis(20))
        .unwrap_err();
    assert!(
        err.to_string()
            .starts_with("no joint state on `test/joints`"),
        "{err}"
    );
}

/// Records the joint positions each cycle computed with.
#[derive(Clone, Default)]
struct SeenQ(Arc<Mutex<Vec<f64>>>);

impl Hook for SeenQ {
    fn after_cycle(&mut self, cycle: &CycleView<'_>) {
        self.0.lock().unwrap().push(cycle.q[0]);
    }
}

#[test]
fn a_refused_joint_state_is_discarded_and_the_cycle_runs_on_the_last_accepted_one() {
    let (lp, mut robot, clock) = wired("loop-refused-state");
    let seen = SeenQ::default();
    let mut lp = lp.with_hook(seen.clone());
    let tick = Tick {
        overrun: false,
        consecutive: 0,
    };
    for k in 0..20u64 {
        clock.lock().unwrap().cycle = k;
        if k == 10 {
            // A state stamped 5 ms back (a replay, a clock jump) with a
            // joint 0.5 rad away: refused, and its q must not be used.
            robot.q[0] += 0.5;
            robot.publish(5e-3, false);
            robot.q[0] -= 0.5;
        } else {
            robot.publish(k as f64 * 1e-3, true);
        }
        assert_eq!(lp.cycle(tick).unwrap(), None, "cycle {k}");
        let _ = robot.command();
    }
    let seen = seen.0.lock().unwrap();
    assert_eq!(seen.len(), 20);
    assert!(
        seen.iter().all(|q0| *q0 == READY[0]),
        "every cycle used an accepted state's q: {seen:?}"
    );
    let rt = lp.runtime();
    assert_eq!(rt.faults().rejected_samples, 1);
    assert_eq!(
        rt.status(),
        Status::Running,
        "one refused state is no fault"
    );
}
