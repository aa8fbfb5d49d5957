//! What starts a cycle and what time the controller sees: the [`Trigger`]
//! of a [`ControlLoop`](super::ControlLoop).
//!
//! - [`RealTime`]: a fixed-rate pacer on the wall clock (a real arm, or a
//!   simulator running in real time). Controller time is wall time since the
//!   trigger was made; wire stamps are wall-clock nanoseconds.
//! - [`OnState`]: one cycle per new joint state, the controller's clock being
//!   that state's stamp (simulated time: an external simulator, or the
//!   built-in one in lockstep), optionally paced to real time. Wire stamps
//!   are nanoseconds of simulated time from 0 (`docs/PAYLOADS.md`, "Sim time").

use super::LoopError;
use crate::cycle::{Pacer, Tick};
use crate::io::InputPort;
use crate::wire;
use std::cell::Cell;
use std::time::{Duration, Instant};

/// Starts cycles and tells the controller's time.
pub trait Trigger: Send {
    /// Wire stamps are nanoseconds since this origin (controller time 0).
    fn epoch_ns(&self) -> u64;

    /// Block until the next cycle is due; `state` is the joint-state port
    /// (polled here by a trigger that starts cycles on new states).
    fn wait(&mut self, state: &mut InputPort) -> Result<Tick, LoopError>;

    /// Controller time now, seconds since the epoch. Read after the inputs
    /// were polled (so that no sample is newer than the cycle) and again
    /// when the command is published (to measure sample ages).
    fn now(&self, state: &InputPort) -> f64;

    /// Cycles that started more than a period late so far.
    fn overruns(&self) -> u64 {
        0
    }
}

/// A fixed rate on the wall clock: [`Pacer`] sleeps most of each period and
/// spins the rest; a cycle that starts more than a period late is an
/// overrun.
pub struct RealTime {
    pacer: Pacer,
    epoch_ns: u64,
}

impl RealTime {
    /// `rate_hz` cycles per second, controller time 0 now.
    pub fn new(rate_hz: f64) -> RealTime {
        RealTime {
            pacer: Pacer::new(rate_hz, Duration::from_micros(200)),
            epoch_ns: wire::now_ns(),
        }
    }
}

impl Trigger for RealTime {
    fn epoch_ns(&self) -> u64 {
        self.epoch_ns
    }

    fn wait(&mut self, _state: &mut InputPort) -> Result<Tick, LoopError> {
        Ok(self.pacer.wait())
    }

    fn now(&self, _state: &InputPort) -> f64 {
        (wire::now_ns() as i128 - self.epoch_ns as i128) as f64 * 1e-9
    }

    fn overruns(&self) -> u64 {
        self.pacer.overruns()
    }
}

/// One cycle per new joint state; the controller's time is the state's
/// stamp (the latest one: the clock never runs backwards). A plant that publishes nothing new for `timeout` (wall time) ends
/// the loop ([`LoopError::PlantSilent`], which `ControlLoop::run` turns into
/// `LoopEnd::PlantSilent`); its inputs' freshness is judged
/// in simulated time, as usual, while it does publish.
pub struct OnState {
    timeout: Duration,
    pacer: Option<Pacer>,
    last: Option<u64>,
    /// How long the plant usually takes to answer (a running mean).
    typical: Duration,
    /// The latest stamp seen, s: the controller's clock.
    clock: Cell<f64>,
}

impl OnState {
    /// As fast as the plant answers.
    pub fn new(timeout: Duration) -> OnState {
        OnState {
            timeout,
            pacer: None,
            last: None,
            typical: Duration::ZERO,
            clock: Cell::new(0.0),
        }
    }

    /// Paced to `rate_hz` on the wall clock as well (a simulated robot shown
    /// in real time).
    pub fn paced(rate_hz: f64, timeout: Duration) -> OnState {
        OnState {
            pacer: Some(Pacer::new(rate_hz, Duration::from_micros(200))),
            ..OnState::new(timeout)
        }
    }
}

impl Trigger for OnState {
    fn epoch_ns(&self) -> u64 {
        0
    }

    fn wait(&mut self, state: &mut InputPort) -> Result<Tick, LoopError> {
        let tick = match self.pacer.as_mut() {
            Some(p) => p.wait(),
            None => Tick {
                overrun: false,
                consecutive: 0,
            },
        };
        let since = Instant::now();
        // A plant in another process takes about as long every step (its
        // physics, its sensors): sleep most of that at once, then poll
        // briefly and sleep in short slices, so that a lockstep pair on
        // shared cores neither burns a core nor wakes up a hundred times a
        // step.
        let head = self.typical * 3 / 4;
        if head > Duration::from_micros(30) {
            std::thread::sleep(head);
        }
        let mut spins = 0u32;
        loop {
            state.poll();
            if let Some(s) = state.sample()
                && self.last != Some(s.sequence)
            {
                self.last = Some(s.sequence);
                // One slow step (a sensor frame computed) must not make the
                // next sleeps overshoot: each step moves the mean a little.
                let waited = since
                    .elapsed()
                    .min(self.typical * 2 + Duration::from_micros(50));
                self.typical = (self.typical * 7 + waited) / 8;
                return Ok(tick);
            }
            if since.elapsed() > self.timeout {
                return Err(LoopError::PlantSilent {
                    topic: state.topic().to_owned(),
                    timeout: self.timeout,
                });
            }
            spins += 1;
            if spins < 20 {
                std::hint::spin_loop();
            } else {
                std::thread::sleep(Duration::from_micros(10));
            }
        }
    }

    fn now(&self, state: &InputPort) -> f64 {
        // The clock never runs backwards: a state stamped before the last
        // one is refused by the runtime, and must not take the other
        // inputs' samples into the controller's future with it.
        let t = self
            .clock
            .get()
            .max(state.sample().map_or(0.0, |s| s.stamp));
        self.clock.set(t);
        t
    }

    fn overruns(&self) -> u64 {
        self.pacer.as_ref().map_or(0, Pacer::overruns)
    }
}
