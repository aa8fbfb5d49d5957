//! The command's side of a cycle: the joint-limit level and every task that
//! ran go through the composer, the saturator makes the result safe to send,
//! and a safe stop brakes instead.

use super::{Fault, OutputFault, Runtime, Status};
use crate::compose::{Level, joint_limit_level};
use std::time::Instant;

impl Runtime {
    /// Composes and saturates; returns when the limits stage began.
    pub(super) fn compose(&mut self, q: &[f64]) -> Instant {
        self.composer.begin();
        let rows = joint_limit_level(
            self.saturator.config(),
            q,
            &mut self.jl_jacobian,
            &mut self.jl_reference,
            &mut self.jl_activation,
        );
        match self.composer.add(&Level::reference(
            rows,
            &self.jl_jacobian,
            &self.jl_reference,
            &self.jl_activation,
        )) {
            Ok(s) => self.jl_stats = s,
            Err(_) => {
                let now = Instant::now();
                self.begin_stop(Fault::BadState);
                self.decelerate();
                return now;
            }
        }
        let mut refused = None;
        for (ti, slot) in self.tasks.iter_mut().enumerate() {
            if !slot.composes {
                continue;
            }
            match self.composer.add(&slot.level()) {
                Ok(stats) => slot.report.stats = stats,
                Err(_) => {
                    // The buffers' check is the composer's own; this only
                    // keeps the robot safe should the two ever disagree.
                    self.faults.bad_outputs += 1;
                    refused = Some(Fault::TaskOutput {
                        task: ti,
                        what: OutputFault::NonFiniteReference,
                    });
                    break;
                }
            }
        }
        if let Some(f) = refused {
            self.begin_stop(f);
        }
        let limits = Instant::now();
        if self.status != Status::Running {
            self.decelerate();
            return limits;
        }
        self.command.copy_from_slice(self.composer.qdot());
        match self.saturator.apply(q, &mut self.command) {
            Ok(report) => {
                if report.saturated() {
                    self.faults.saturated_cycles += 1;
                }
            }
            Err(_) => {
                self.command.copy_from_slice(self.saturator.last());
                self.begin_stop(Fault::BadCommand);
                self.decelerate();
            }
        }
        limits
    }

    /// Safe-stop command: [`Saturator::brake`], within the acceleration and
    /// (when known: `[robot] jerk_max`, the Franka table for a Panda) jerk
    /// limits, then zero.
    pub(super) fn decelerate(&mut self) {
        if self.saturator.brake(&mut self.command) && self.status == Status::Stopping {
            self.status = Status::Stopped;
        }
    }
}
