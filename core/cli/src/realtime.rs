//! Real-time scheduling for the control thread (`priostack run
//! --rt-priority N`): on a PREEMPT_RT or ordinary Linux kernel, a
//! `SCHED_FIFO` control thread is never preempted by the monitoring,
//! recording or transport threads, nor by other processes below its
//! priority, so a busy machine (a flooding monitoring client, a build) no
//! longer stretches its cycle. Needs `CAP_SYS_NICE` or an `rtprio` limit
//! (`/etc/security/limits.conf`) of at least N.

use anyhow::{Result, bail};

/// Put the calling thread under `SCHED_FIFO` at `priority` (1–99). Call it
/// from the control thread after the helper threads are started: threads
/// created later by this one inherit the policy.
#[cfg(target_os = "linux")]
pub fn enter(priority: i32) -> Result<()> {
    if !(1..=99).contains(&priority) {
        bail!("--rt-priority {priority}: SCHED_FIFO priorities are 1 to 99");
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid, initialised sched_param that outlives the
    // call; pid 0 names the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc != 0 {
        let e = std::io::Error::last_os_error();
        bail!(
            "--rt-priority {priority}: cannot switch the control thread to SCHED_FIFO ({e}); \
             run with CAP_SYS_NICE or raise the rtprio limit of this user"
        );
    }
    Ok(())
}

/// Not available: real-time scheduling is implemented for Linux only.
#[cfg(not(target_os = "linux"))]
pub fn enter(priority: i32) -> Result<()> {
    bail!("--rt-priority {priority}: SCHED_FIFO is supported on Linux only");
}

/// The calling thread's scheduling policy name, for reports.
pub fn policy() -> &'static str {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: no arguments besides the calling thread (pid 0).
        match unsafe { libc::sched_getscheduler(0) } {
            libc::SCHED_FIFO => "SCHED_FIFO",
            libc::SCHED_RR => "SCHED_RR",
            _ => "SCHED_OTHER",
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        "default"
    }
}
