//! `priostack replay`: re-run a stack on a recording made by `priostack sim
//! --record` and say whether every command is bit-for-bit the recorded one;
//! plus the recording side of `sim --record`.

use anyhow::{Context, Result};
use priostack_engine::cycle::{InputSample, Runtime};
use priostack_engine::monitor::{CycleTimes, Names, Snapshot};
use priostack_record::{RecordError, Recorder};
use std::path::{Path, PathBuf};

/// Arguments of `priostack replay`.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// Recording (`priostack sim --record FILE.mcap`).
    pub recording: PathBuf,
    /// Stack to run instead of the recorded one (same inputs, in the same order).
    pub stack: Option<PathBuf>,
}

/// Run `priostack replay`: exit status 1 when some command differs.
pub fn run(args: &ReplayArgs) -> Result<()> {
    let report = priostack_record::replay(&args.recording, args.stack.as_deref())
        .with_context(|| format!("replaying {}", args.recording.display()))?;
    match report.first_mismatch {
        None => {
            println!("{} cycles, all commands bit-identical", report.cycles);
            Ok(())
        }
        Some(m) => {
            println!(
                "commands differ from cycle {} (t = {} s): joint {} recorded {}, replayed {}",
                m.cycle, m.time, m.joint, m.recorded, m.replayed
            );
            std::process::exit(1);
        }
    }
}

/// Records a lockstep run from the observer hook: the recorder is created at
/// the first cycle (it needs the runtime); monitoring states are recorded at
/// the stack's `[monitor] rate_hz`. The first error stops recording and is
/// returned by [`SimRecording::finish`].
pub struct SimRecording {
    path: PathBuf,
    state: Option<(Recorder, Snapshot, Names, u64)>,
    error: Option<RecordError>,
}

impl SimRecording {
    /// Record to `path` (created at the first cycle).
    pub fn new(path: &Path) -> SimRecording {
        SimRecording {
            path: path.to_path_buf(),
            state: None,
            error: None,
        }
    }

    /// The hook of `experiment::run_observed`.
    pub fn observe(
        &mut self,
        rt: &Runtime,
        time: f64,
        q: &[f64],
        samples: &[Option<InputSample<'_>>],
    ) {
        if self.error.is_some() {
            return;
        }
        if let Err(e) = self.try_observe(rt, time, q, samples) {
            self.error = Some(e);
        }
    }

    fn try_observe(
        &mut self,
        rt: &Runtime,
        time: f64,
        q: &[f64],
        samples: &[Option<InputSample<'_>>],
    ) -> Result<(), RecordError> {
        if self.state.is_none() {
            let every = (rt.stack().robot.rate_hz / rt.stack().monitor.rate_hz)
                .round()
                .max(1.0) as u64;
            self.state = Some((
                Recorder::create(&self.path, rt)?,
                Snapshot::for_runtime(rt),
                Names::of(rt),
                every,
            ));
        }
        let (rec, snap, names, every) = self.state.as_mut().expect("created above");
        rec.record_cycle(time, q, samples, rt.command(), rt.status())?;
        if rec.cycles() % *every == 1 || *every == 1 {
            snap.fill(rt, q, CycleTimes::default());
            rec.record_monitor(time, &snap.to_json(names))?;
        }
        Ok(())
    }

    /// Write more into the file (the Foxglove view's channels) once it
    /// exists; the first error stops recording.
    pub fn with_recorder(&mut self, f: impl FnOnce(&mut Recorder) -> Result<(), RecordError>) {
        if self.error.is_some() {
            return;
        }
        if let Some((rec, ..)) = self.state.as_mut()
            && let Err(e) = f(rec)
        {
            self.error = Some(e);
        }
    }

    /// Close the file; the number of cycles recorded.
    pub fn finish(self) -> Result<u64> {
        if let Some(e) = self.error {
            return Err(e.into());
        }
        let Some((rec, ..)) = self.state else {
            anyhow::bail!(
                "{}: no cycle was run, nothing recorded",
                self.path.display()
            );
        };
        let cycles = rec.cycles();
        rec.finish()?;
        Ok(cycles)
    }
}
