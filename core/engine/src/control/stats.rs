//! What a control loop measures while it runs, without allocating: cycle
//! times, overruns and, per input, the age of the sample a published command
//! was computed from.

use crate::cycle::CycleStats;
use hdrhistogram::Histogram;
use std::time::Duration;

/// Longest sample age recorded exactly, ns (100 s; longer ages count as this).
const AGE_MAX_NS: u64 = 100_000_000_000;

/// p50 / p99 / max of one input's sample ages, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AgeSummary {
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Largest, ms.
    pub max_ms: f64,
    /// Commands the ages were measured at.
    pub count: u64,
}

/// Ages of one input's samples at the moment each command left: publish
/// time minus the sample's acquisition stamp (`stamp_ns` of its header).
/// A log-bucketed histogram (1 % resolution) sized at start-up.
#[derive(Clone, Debug)]
pub struct SampleAges {
    hist: Histogram<u32>,
}

impl Default for SampleAges {
    fn default() -> Self {
        SampleAges {
            hist: Histogram::new_with_bounds(1, AGE_MAX_NS, 2).expect("valid histogram bounds"),
        }
    }
}

impl SampleAges {
    /// Record an age in seconds (negative ages, a sample stamped in the
    /// future by a clock that jumped, count as 0).
    pub fn record(&mut self, age_s: f64) {
        let ns = (age_s * 1e9).clamp(0.0, AGE_MAX_NS as f64) as u64;
        self.hist.saturating_record(ns.max(1));
    }

    /// The summary so far.
    pub fn summary(&self) -> AgeSummary {
        if self.hist.is_empty() {
            return AgeSummary::default();
        }
        let ms = |ns: u64| ns as f64 * 1e-6;
        AgeSummary {
            p50_ms: ms(self.hist.value_at_quantile(0.5)),
            p99_ms: ms(self.hist.value_at_quantile(0.99)),
            max_ms: ms(self.hist.max()),
            count: self.hist.len(),
        }
    }
}

/// Everything a loop has measured so far.
#[derive(Clone, Debug)]
pub struct LoopStats {
    /// Time from the trigger's wake-up to the command being published.
    pub cycle: CycleStats,
    /// That time for the last cycle, ns.
    pub last_cycle_ns: u64,
    /// Cycles started more than a period late.
    pub overruns: u64,
    /// Per input, in the runtime's input order.
    pub ages: Vec<SampleAges>,
}

impl LoopStats {
    /// Room for `inputs` inputs, cycle times up to `bound`.
    pub fn new(inputs: usize, bound: Duration) -> LoopStats {
        LoopStats {
            cycle: CycleStats::new(bound),
            last_cycle_ns: 0,
            overruns: 0,
            ages: vec![SampleAges::default(); inputs],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ages_have_one_percent_resolution_and_an_exact_maximum_bucket() {
        let mut a = SampleAges::default();
        assert_eq!(a.summary(), AgeSummary::default());
        for k in 1..=100 {
            a.record(k as f64 * 1e-3); // 1 .. 100 ms
        }
        let s = a.summary();
        assert_eq!(s.count, 100);
        assert!((s.p50_ms - 50.0).abs() <= 0.5, "{s:?}");
        assert!((s.p99_ms - 99.0).abs() <= 1.0, "{s:?}");
        assert!((s.max_ms - 100.0).abs() <= 1.0, "{s:?}");
        a.record(-1.0);
        a.record(1e6);
        assert_eq!(a.summary().count, 102);
        assert!(a.summary().max_ms >= 99_000.0);
    }

    #[test]
    fn recording_does_not_allocate() {
        let mut a = SampleAges::default();
        let before = std::hint::black_box(a.hist.distinct_values());
        for k in 0..10_000 {
            a.record(k as f64 * 1e-5);
        }
        assert_eq!(a.hist.distinct_values(), before, "no resize");
    }
}
