//! The robot side of a remote command stream: when commands stop arriving
//! (controller crashed, network cut), the robot must not keep the last
//! velocity nor jump to zero, but decelerate within its acceleration limits.

/// Forwards the latest joint-velocity command while it is fresh; once none
/// has arrived for `timeout` seconds, decelerates to zero within the
/// acceleration limits (whole vector scaled, so the direction is kept) and
/// holds zero until a new command arrives. Allocation-free after
/// construction.
#[derive(Clone, Debug)]
pub struct CommandWatchdog {
    timeout: f64,
    qdd_max: Vec<f64>,
    received: Vec<f64>,
    last_rx: Option<f64>,
    output: Vec<f64>,
    expired: bool,
    timeouts: u64,
    refused: u64,
}

impl CommandWatchdog {
    /// A watchdog for `qdd_max.len()` joints that expires `timeout` seconds
    /// after the last command.
    ///
    /// # Panics
    /// If `timeout` is not finite and > 0 or an acceleration limit is not
    /// finite and > 0 (robot constants, not user input at run time).
    pub fn new(timeout: f64, qdd_max: Vec<f64>) -> CommandWatchdog {
        assert!(
            timeout.is_finite() && timeout > 0.0,
            "CommandWatchdog: timeout {timeout} must be finite and > 0"
        );
        assert!(
            qdd_max.iter().all(|a| a.is_finite() && *a > 0.0),
            "CommandWatchdog: acceleration limits must be finite and > 0"
        );
        let n = qdd_max.len();
        CommandWatchdog {
            timeout,
            qdd_max,
            received: vec![0.0; n],
            last_rx: None,
            output: vec![0.0; n],
            expired: false,
            timeouts: 0,
            refused: 0,
        }
    }

    /// A command arrived at `time` (s). Commands of the wrong length or with
    /// non-finite values are refused (counted) and do not feed the watchdog.
    pub fn receive(&mut self, time: f64, qdot: &[f64]) -> bool {
        if qdot.len() != self.received.len() || !qdot.iter().all(|v| v.is_finite()) {
            self.refused += 1;
            return false;
        }
        self.received.copy_from_slice(qdot);
        self.last_rx = Some(time);
        true
    }

    /// Stop forwarding commands: from now on every output is a braking step
    /// from the last one, then zero (the robot side's own safe stop, on a
    /// signal). A later [`CommandWatchdog::receive`] resumes.
    pub fn stop(&mut self) {
        self.last_rx = None;
    }

    /// The velocity to apply for the period of `dt` seconds starting at
    /// `time`: the latest command while fresh, else one braking step from the
    /// previous output.
    pub fn output(&mut self, time: f64, dt: f64) -> &[f64] {
        // 1 ns of slack: clock differences of decimal periods do not round exactly.
        let fresh = self
            .last_rx
            .is_some_and(|t| time - t <= self.timeout + 1e-9);
        if fresh {
            self.expired = false;
            self.output.copy_from_slice(&self.received);
            return &self.output;
        }
        if !self.expired {
            self.expired = true;
            if self.last_rx.is_some() {
                self.timeouts += 1;
            }
        }
        // Scale by s ≥ max_i (1 − qdd_i·dt/|v_i|): no joint slows faster than its limit.
        let mut s: f64 = 0.0;
        for (v, a) in self.output.iter().zip(&self.qdd_max) {
            if v.abs() > 0.0 {
                s = s.max(1.0 - a * dt / v.abs());
            }
        }
        self.output.iter_mut().for_each(|v| *v *= s);
        &self.output
    }

    /// True while the stream is timed out (braking or holding zero).
    pub fn expired(&self) -> bool {
        self.expired
    }

    /// Times the stream timed out.
    pub fn timeouts(&self) -> u64 {
        self.timeouts
    }

    /// Commands refused by [`CommandWatchdog::receive`].
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// The timeout, s.
    pub fn timeout(&self) -> f64 {
        self.timeout
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const QDD: [f64; 3] = [15.0, 7.5, 10.0];

    #[test]
    fn a_silent_stream_decelerates_within_the_limits_then_holds_zero() {
        let dt = 0.001;
        let mut w = CommandWatchdog::new(0.02, QDD.to_vec());
        let cmd = [1.0, -0.5, 0.25];
        let mut prev = [0.0; 3];
        let mut first_zero = None;
        for k in 0..400 {
            let t = k as f64 * dt;
            // Commands for the first 100 ms, then the controller dies.
            if k < 100 {
                assert!(w.receive(t, &cmd));
            }
            let out: Vec<f64> = w.output(t, dt).to_vec();
            if k < 120 {
                assert_eq!(out, cmd, "fresh until the 20 ms timeout (cycle {k})");
                assert!(!w.expired());
            } else {
                assert!(w.expired(), "cycle {k}");
                for i in 0..3 {
                    assert!(
                        (out[i] - prev[i]).abs() <= QDD[i] * dt + 1e-12,
                        "cycle {k} joint {i}: {} -> {}",
                        prev[i],
                        out[i]
                    );
                    // Never reverses: keeps the sign of the last command or is 0.
                    assert!(out[i] * cmd[i] >= 0.0, "cycle {k} joint {i} reversed");
                }
                // Direction kept: proportional to the last command.
                let s = out[0] / cmd[0];
                for i in 0..3 {
                    assert!((out[i] - s * cmd[i]).abs() < 1e-12, "direction at {k}");
                }
                if out.iter().all(|v| *v == 0.0) && first_zero.is_none() {
                    first_zero = Some(k);
                }
            }
            prev.copy_from_slice(&out);
        }
        // Joint 1 sets the pace: 0.5 rad/s at 7.5 rad/s² takes 66.7 ms, so the 67th
        // braking output (cycles 120, 121, …) is the first zero.
        let z = first_zero.expect("reaches zero");
        assert_eq!(z, 119 + 67, "stops as fast as the limiting joint allows");
        assert_eq!(prev, [0.0; 3], "holds zero");
        assert_eq!(w.timeouts(), 1);
    }

    #[test]
    fn bad_commands_are_refused_and_a_new_command_resumes() {
        let dt = 0.001;
        let mut w = CommandWatchdog::new(0.02, QDD.to_vec());
        assert!(!w.receive(0.0, &[f64::NAN, 0.0, 0.0]));
        assert!(!w.receive(0.0, &[0.0, 0.0]));
        assert_eq!(w.refused(), 2);
        // Never commanded: expired from the start, holding zero.
        assert_eq!(w.output(0.0, dt), &[0.0; 3]);
        assert!(w.expired());
        assert_eq!(w.timeouts(), 0, "no stream yet is not a timeout");
        assert!(w.receive(0.001, &[0.1, 0.0, 0.0]));
        assert_eq!(w.output(0.001, dt), &[0.1, 0.0, 0.0]);
        assert!(!w.expired());
    }
}
