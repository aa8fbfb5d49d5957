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
/// stamp. A plant that publishes nothing new for `timeout` (wall time) ends
/// the loop with [`LoopError::PlantSilent`]; its inputs' freshness is judged
/// in simulated time, as usual, while it does publish.
pub struct OnState {
    timeout: Duration,
    pacer: Option<Pacer>,
    last: Option<u64>,
}

impl OnState {
    /// As fast as the plant answers.
    pub fn new(timeout: Duration) -> OnState {
        OnState {
            timeout,
            pacer: None,
            last: None,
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
        let mut spins = 0u32;
        loop {
            state.poll();
            if let Some(s) = state.sample()
                && self.last != Some(s.sequence)
            {
                self.last = Some(s.sequence);
                return Ok(tick);
            }
            if since.elapsed() > self.timeout {
                return Err(LoopError::PlantSilent {
                    topic: state.topic().to_owned(),
                    timeout: self.timeout,
                });
            }
            // A plant in another process answers within microseconds to
            // milliseconds: spin briefly, then yield the core to it.
            spins += 1;
            if spins < 100 {
                std::hint::spin_loop();
            } else {
                std::thread::sleep(Duration::from_micros(20));
            }
        }
    }

    fn now(&self, state: &InputPort) -> f64 {
        state.sample().map_or(0.0, |s| s.stamp)
    }

    fn overruns(&self) -> u64 {
        self.pacer.as_ref().map_or(0, Pacer::overruns)
    }
}
