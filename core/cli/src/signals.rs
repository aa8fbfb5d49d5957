//! SIGINT and SIGTERM: the first asks for a safe stop (the controller
//! decelerates within the limits and publishes the stopping commands;
//! `sim-robot` brakes its arm), then the command reports and exits with
//! 128 + the signal (130, 143); a second signal exits at once with that code.

use anyhow::{Context, Result};
use priostack_engine::control::StopHandle;
use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;
use std::sync::atomic::{AtomicI32, Ordering};

/// The first signal received, 0 before.
static RECEIVED: AtomicI32 = AtomicI32::new(0);

/// Watch for SIGINT/SIGTERM on a thread of its own for the rest of the process.
pub fn stop_on_signals(stop: StopHandle) -> Result<()> {
    let mut signals = Signals::new([SIGINT, SIGTERM]).context("installing signal handlers")?;
    std::thread::Builder::new()
        .name("priostack-signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                if RECEIVED.load(Ordering::SeqCst) != 0 {
                    eprintln!("second signal: exiting now");
                    std::process::exit(128 + sig);
                }
                RECEIVED.store(sig, Ordering::SeqCst);
                let name = if sig == SIGINT { "SIGINT" } else { "SIGTERM" };
                eprintln!("{name}: safe stop (send it again to exit at once)");
                stop.stop();
            }
        })
        .context("starting the signal thread")?;
    Ok(())
}

/// The exit status for a run a signal stopped: `Ended` with 128 + signal.
pub fn ended() -> Option<anyhow::Error> {
    let sig = RECEIVED.load(Ordering::SeqCst);
    (sig != 0).then(|| {
        let name = if sig == SIGINT { "SIGINT" } else { "SIGTERM" };
        crate::exit::Ended::error((128 + sig) as u8, format!("stopped by {name}"))
    })
}
