//! Keeping a fixed cycle rate and measuring cycle times without allocating.

use std::time::{Duration, Instant};

/// Waits for the start of each period: sleeps most of the way, then spins the
/// last `spin` so that a coarse timer wake-up does not make the cycle late.
/// A cycle that starts more than one period late is an overrun: the schedule
/// restarts from now instead of running a burst of catch-up cycles.
#[derive(Debug)]
pub struct Pacer {
    period: Duration,
    spin: Duration,
    next: Option<Instant>,
    overruns: u64,
    consecutive: u32,
}

/// What [`Pacer::wait`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// The cycle started more than a period after it was due.
    pub overrun: bool,
    /// Consecutive overruns including this one.
    pub consecutive: u32,
}

impl Pacer {
    /// A pacer at `rate_hz` that spins the last `spin` of each period.
    pub fn new(rate_hz: f64, spin: Duration) -> Pacer {
        Pacer {
            period: Duration::from_secs_f64(1.0 / rate_hz),
            spin,
            next: None,
            overruns: 0,
            consecutive: 0,
        }
    }

    /// The period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Overruns so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Block until the next period starts.
    pub fn wait(&mut self) -> Tick {
        let now = Instant::now();
        let Some(due) = self.next else {
            self.next = Some(now + self.period);
            return Tick {
                overrun: false,
                consecutive: 0,
            };
        };
        if now > due + self.period {
            self.overruns += 1;
            self.consecutive += 1;
            self.next = Some(now + self.period);
            return Tick {
                overrun: true,
                consecutive: self.consecutive,
            };
        }
        self.consecutive = 0;
        if let Some(sleep) = due
            .checked_duration_since(now)
            .and_then(|d| d.checked_sub(self.spin))
        {
            std::thread::sleep(sleep);
        }
        while Instant::now() < due {
            std::hint::spin_loop();
        }
        self.next = Some(due + self.period);
        Tick {
            overrun: false,
            consecutive: 0,
        }
    }
}

/// A histogram of durations in 1 µs buckets up to a bound (longer ones land
/// in the last bucket, the true maximum is kept apart): percentiles without
/// storing samples or allocating after construction.
#[derive(Clone, Debug)]
pub struct CycleStats {
    buckets: Vec<u32>,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl CycleStats {
    /// Buckets for durations up to `bound`.
    pub fn new(bound: Duration) -> CycleStats {
        CycleStats {
            buckets: vec![0; bound.as_micros().max(1) as usize + 1],
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }

    /// Add one duration.
    pub fn record(&mut self, ns: u64) {
        let i = ((ns / 1000) as usize).min(self.buckets.len() - 1);
        self.buckets[i] = self.buckets[i].saturating_add(1);
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
    }

    /// Number of durations recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest duration, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Mean duration, ns.
    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// The `p`-quantile (0..=1) in µs: the upper edge of the bucket holding it.
    pub fn quantile_us(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let target = (p.clamp(0.0, 1.0) * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += u64::from(n);
            if seen >= target {
                return if i == self.buckets.len() - 1 {
                    self.max_ns as f64 / 1000.0
                } else {
                    (i + 1) as f64
                };
            }
        }
        self.max_ns as f64 / 1000.0
    }

    /// Forget everything.
    pub fn clear(&mut self) {
        self.buckets.fill(0);
        self.count = 0;
        self.max_ns = 0;
        self.sum_ns = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut s = CycleStats::new(Duration::from_millis(1));
        for us in 1..=100u64 {
            s.record(us * 1000 - 500); // 0.5 µs inside bucket us-1
        }
        assert_eq!(s.count(), 100);
        assert_eq!(s.quantile_us(0.5), 50.0);
        assert_eq!(s.quantile_us(0.99), 99.0);
        assert_eq!(s.quantile_us(1.0), 100.0);
        assert_eq!(s.max_ns(), 99_500);
        s.record(5_000_000); // beyond the bound: reported through max
        assert_eq!(s.quantile_us(1.0), 5000.0);
    }

    #[test]
    fn pacer_counts_a_stall_as_an_overrun() {
        // Only what a stall guarantees is asserted (a sleep never returns
        // early); nothing depends on how punctual this machine is.
        let mut p = Pacer::new(1000.0, Duration::from_micros(200));
        p.wait();
        std::thread::sleep(Duration::from_millis(5));
        let t = p.wait();
        assert!(t.overrun && t.consecutive >= 1, "{t:?}");
        assert!(p.overruns() >= 1);
    }
}
