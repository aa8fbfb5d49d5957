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

/// Let the calling thread's short sleeps end on time: a sim-time loop
/// waits for the plant's next state in sleeps of tens of microseconds
/// (`OnState`), which Linux's default 50 µs timer slack would stretch to
/// about 70 µs each, and a lockstep pair waits on each other every step.
/// Best effort: without it the run is only slower.
pub fn fine_timer_slack() {
    #[cfg(target_os = "linux")]
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument (nanoseconds)
    // and changes only the calling thread's timer slack.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1000 as libc::c_ulong);
    }
}

/// Pin the calling thread (and the processes it starts from now on, which
/// inherit its mask) to CPU `cpu` of the ones this process may use. A
/// lockstep pair (controller thread and plant process) on one core hands
/// the core back and forth; two pairs unpinned migrate between the cores
/// and wake each other's caches up. Best effort.
pub fn pin_to_cpu(cpu: usize) {
    #[cfg(target_os = "linux")]
    // SAFETY: `set` is a zero-initialised cpu_set_t that outlives the calls;
    // pid 0 names the calling thread; CPU_SET writes within the set.
    unsafe {
        let mut allowed: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut allowed) != 0 {
            return;
        }
        let cpus: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &allowed))
            .collect();
        if cpus.is_empty() {
            return;
        }
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpus[cpu % cpus.len()], &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
    #[cfg(not(target_os = "linux"))]
    let _ = cpu;
}
