//! SIGINT and SIGTERM: the first asks the control loop for a safe stop (it
//! decelerates within the limits, publishes the stopping commands, reports
//! and exits with its usual code); a second exits at once with code 130
//! (SIGINT) or 143 (SIGTERM), the shell's convention for a signal.

use anyhow::{Context, Result};
use priostack_engine::control::StopHandle;
use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;

/// Watch for SIGINT/SIGTERM on a thread of its own for the rest of the process.
pub fn stop_on_signals(stop: StopHandle) -> Result<()> {
    let mut signals = Signals::new([SIGINT, SIGTERM]).context("installing signal handlers")?;
    std::thread::Builder::new()
        .name("priostack-signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                if stop.requested() {
                    eprintln!("second signal: exiting now");
                    std::process::exit(128 + sig);
                }
                let name = if sig == SIGINT { "SIGINT" } else { "SIGTERM" };
                eprintln!("{name}: safe stop (send it again to exit at once)");
                stop.stop();
            }
        })
        .context("starting the signal thread")?;
    Ok(())
}
