//! Reading a recording back and re-running a stack on it.

use crate::format::{OwnedSample, f64_from, f64s_from, input_from, status_from};
use crate::{FORMAT, TOPIC_CHANGE, TOPIC_CYCLE, TOPIC_INPUT_PREFIX, TOPIC_STACK};
use priostack_engine::config::{ConfigError, Stack};
use priostack_engine::cycle::{BuildError, CycleError, InputSample, Status};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Reading or replaying a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The recording.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not valid MCAP.
    #[error("{path}: not a valid MCAP file: {source}")]
    Mcap {
        /// The recording.
        path: PathBuf,
        /// Why.
        source: mcap::McapError,
    },
    /// Valid MCAP but not a priostack recording, or a malformed message.
    #[error("{path}: {topic} message {index}: {what}")]
    Format {
        /// The recording.
        path: PathBuf,
        /// Topic of the offending message.
        topic: String,
        /// Its 1-based position on that topic.
        index: u64,
        /// What is wrong.
        what: String,
    },
    /// No stack message.
    #[error("{path}: no {TOPIC_STACK} message: not a priostack recording")]
    NoStack {
        /// The recording.
        path: PathBuf,
    },
    /// The recorded (or override) stack does not parse.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The stack could not be loaded (robot, plugins, calibrations).
    #[error(transparent)]
    Build(#[from] BuildError),
    /// The replayed stack's inputs are not the recorded ones.
    #[error(
        "{path}: the stack's inputs [{stack}] differ from the recorded inputs [{recorded}] (names and order must match)"
    )]
    Inputs {
        /// The recording.
        path: PathBuf,
        /// The replayed stack's inputs.
        stack: String,
        /// The recorded inputs.
        recorded: String,
    },
    /// The runtime refused a cycle.
    #[error("{path}: cycle {cycle}: {source}")]
    Cycle {
        /// The recording.
        path: PathBuf,
        /// Cycle.
        cycle: u64,
        /// Why.
        source: CycleError,
    },
}

/// One recorded cycle: what the runtime was given and answered.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordedCycle {
    /// 1-based cycle index.
    pub cycle: u64,
    /// Cycle time, s.
    pub time: f64,
    /// Joint positions given.
    pub q: Vec<f64>,
    /// Command returned.
    pub command: Vec<f64>,
    /// Runtime status after the cycle (`None` if unknown to this version).
    pub status: Option<Status>,
}

/// A recorded cycle with the latest sample of every input, owned.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayCycle {
    /// The cycle.
    pub cycle: RecordedCycle,
    /// Latest sample per input (in [`Replay::input_names`] order) at that cycle.
    pub samples: Vec<Option<OwnedSample>>,
}

/// An opened recording.
pub struct Replay {
    path: PathBuf,
    bytes: Vec<u8>,
    stack: Value,
    input_names: Vec<String>,
}

impl Replay {
    /// Read `path` and its stack message.
    pub fn open(path: &Path) -> Result<Replay, ReplayError> {
        let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mcap_err = |source| ReplayError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        let format_err = |what: String| ReplayError::Format {
            path: path.to_path_buf(),
            topic: TOPIC_STACK.into(),
            index: 1,
            what,
        };
        let mut stack = None;
        for m in mcap::MessageStream::new(&bytes).map_err(mcap_err)? {
            let m = m.map_err(mcap_err)?;
            if m.channel.topic == TOPIC_STACK {
                stack = Some(
                    serde_json::from_slice::<Value>(&m.data)
                        .map_err(|e| format_err(format!("not JSON: {e}")))?,
                );
                break;
            }
        }
        let stack = stack.ok_or_else(|| ReplayError::NoStack {
            path: path.to_path_buf(),
        })?;
        let format = stack["record"]["format"].as_str().unwrap_or("none");
        if format != FORMAT {
            return Err(format_err(format!(
                "record.format is `{format}`; this version reads `{FORMAT}`"
            )));
        }
        if !stack["text"].is_string() || !stack["path"].is_string() {
            return Err(format_err("no string `text` and `path`".into()));
        }
        let input_names = stack["record"]["inputs"]
            .as_array()
            .and_then(|a| {
                a.iter()
                    .map(|i| i["name"].as_str().map(str::to_owned))
                    .collect::<Option<Vec<_>>>()
            })
            .ok_or_else(|| format_err("record.inputs is not a list of {name}".into()))?;
        Ok(Replay {
            path: path.to_path_buf(),
            bytes,
            stack,
            input_names,
        })
    }

    /// The recording's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// The recorded stack message (`stack_json` plus `record`).
    pub fn stack_json(&self) -> &Value {
        &self.stack
    }
    /// Text of the recorded stack file.
    pub fn stack_text(&self) -> &str {
        self.stack["text"].as_str().unwrap_or_default()
    }
    /// The stack file as named when recording.
    pub fn stack_path(&self) -> &Path {
        Path::new(self.stack["path"].as_str().unwrap_or_default())
    }
    /// Where the stack was, absolute: its relative paths resolve from here.
    pub fn stack_file(&self) -> PathBuf {
        let dir = Path::new(self.stack["record"]["dir"].as_str().unwrap_or_default());
        match self.stack_path().file_name() {
            Some(name) => dir.join(name),
            None => dir.join("stack.toml"),
        }
    }
    /// Recorded input names, in cycle order.
    pub fn input_names(&self) -> &[String] {
        &self.input_names
    }

    /// The recorded stack, parsed as if it were still at [`Replay::stack_file`].
    pub fn stack(&self) -> Result<Stack, ConfigError> {
        Stack::from_str(self.stack_text(), &self.stack_file())
    }

    /// The cycles, in order.
    pub fn cycles(&self) -> Result<Cycles<'_>, ReplayError> {
        let stream = mcap::MessageStream::new(&self.bytes).map_err(|source| ReplayError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        Ok(Cycles {
            replay: self,
            stream,
            latest: vec![None; self.input_names.len()],
            current: RecordedCycle::default(),
            counts: Default::default(),
            changes: Vec::new(),
            done: false,
        })
    }
}

/// Streams the cycles of a [`Replay`], keeping each input's latest sample.
///
/// [`Cycles::advance`] moves without copying samples; the [`Iterator`] yields
/// owned [`ReplayCycle`]s (copies of every latest sample: for inspection).
pub struct Cycles<'a> {
    replay: &'a Replay,
    stream: mcap::MessageStream<'a>,
    latest: Vec<Option<OwnedSample>>,
    current: RecordedCycle,
    counts: std::collections::HashMap<u16, u64>,
    /// `/priostack/change` messages for the current cycle.
    changes: Vec<Value>,
    done: bool,
}

impl Cycles<'_> {
    /// Go to the next cycle; `false` at the end.
    pub fn advance(&mut self) -> Result<bool, ReplayError> {
        if self.done {
            return Ok(false);
        }
        let path = &self.replay.path;
        self.changes.clear();
        while let Some(m) = self.stream.next() {
            let m = m.map_err(|source| ReplayError::Mcap {
                path: path.clone(),
                source,
            })?;
            let topic = m.channel.topic.as_str();
            let index = {
                let c = self.counts.entry(m.channel.id).or_insert(0);
                *c += 1;
                *c
            };
            let err = |what: String| ReplayError::Format {
                path: path.clone(),
                topic: topic.to_owned(),
                index,
                what,
            };
            let input = topic
                .strip_prefix(TOPIC_INPUT_PREFIX)
                .map(|name| self.replay.input_names.iter().position(|n| n == name));
            if topic != TOPIC_CYCLE && topic != TOPIC_CHANGE && input.is_none() {
                continue;
            }
            let v: Value =
                serde_json::from_slice(&m.data).map_err(|e| err(format!("not JSON: {e}")))?;
            if topic == TOPIC_CHANGE {
                if v["cycle"].as_u64() != Some(self.current.cycle + 1) {
                    return Err(err(format!(
                        "a change for cycle {} after cycle {}",
                        v["cycle"], self.current.cycle
                    )));
                }
                self.changes.push(v);
                continue;
            }
            match input {
                Some(None) => return Err(err("input not declared in the stack message".into())),
                Some(Some(i)) => {
                    let (cycle, sample) = input_from(&v).map_err(|e| err(e.into()))?;
                    if cycle != self.current.cycle + 1 {
                        return Err(err(format!(
                            "sample of cycle {cycle} after cycle {}",
                            self.current.cycle
                        )));
                    }
                    self.latest[i] = Some(sample);
                }
                None => {
                    let cycle = v["cycle"]
                        .as_u64()
                        .ok_or_else(|| err("no `cycle`".into()))?;
                    if cycle != self.current.cycle + 1 {
                        return Err(err(format!(
                            "cycle {cycle} follows cycle {}",
                            self.current.cycle
                        )));
                    }
                    let time = f64_from(&v["time"]).ok_or_else(|| err("bad `time`".into()))?;
                    let q = f64s_from(&v["q"]).ok_or_else(|| err("bad `q`".into()))?;
                    let command =
                        f64s_from(&v["command"]).ok_or_else(|| err("bad `command`".into()))?;
                    self.current = RecordedCycle {
                        cycle,
                        time,
                        q,
                        command,
                        status: v["status"].as_str().and_then(status_from),
                    };
                    return Ok(true);
                }
            }
        }
        self.done = true;
        Ok(false)
    }

    /// The cycle [`Cycles::advance`] moved to.
    pub fn current(&self) -> &RecordedCycle {
        &self.current
    }

    /// The latest sample of every input at the current cycle.
    pub fn latest(&self) -> &[Option<OwnedSample>] {
        &self.latest
    }

    /// The changes from outside the cycle applied before the current cycle
    /// (`/priostack/change` messages, in order).
    pub fn changes(&self) -> &[Value] {
        &self.changes
    }
}

impl Iterator for Cycles<'_> {
    type Item = Result<ReplayCycle, ReplayError>;
    fn next(&mut self) -> Option<Self::Item> {
        match self.advance() {
            Ok(true) => Some(Ok(ReplayCycle {
                cycle: self.current.clone(),
                samples: self.latest.clone(),
            })),
            Ok(false) => None,
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

/// The first command that differs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mismatch {
    /// 1-based cycle.
    pub cycle: u64,
    /// Its time, s.
    pub time: f64,
    /// 0-based joint.
    pub joint: usize,
    /// Recorded command (NaN when the recorded command is shorter).
    pub recorded: f64,
    /// Replayed command (NaN when the replayed command is shorter).
    pub replayed: f64,
}

/// Outcome of [`replay`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplayReport {
    /// Cycles replayed (up to and including the first mismatch).
    pub cycles: u64,
    /// The first differing command value, if any.
    pub first_mismatch: Option<Mismatch>,
}

/// Re-run the recorded stack (or `stack_override`) on the recorded inputs,
/// each input holding its latest recorded sample, and compare every command
/// with the recorded one bit for bit (`f64::to_bits`). Stops at the first
/// difference.
pub fn replay(path: &Path, stack_override: Option<&Path>) -> Result<ReplayReport, ReplayError> {
    let rec = Replay::open(path)?;
    let stack = match stack_override {
        Some(p) => Stack::load(p)?,
        None => rec.stack()?,
    };
    let mut rt = priostack_plugin_host::runtime(stack)?;
    let names: Vec<&str> = rt.input_names().collect();
    if names != rec.input_names() {
        return Err(ReplayError::Inputs {
            path: path.to_path_buf(),
            stack: names.join(", "),
            recorded: rec.input_names().join(", "),
        });
    }
    let mut cycles = rec.cycles()?;
    let mut report = ReplayReport {
        cycles: 0,
        first_mismatch: None,
    };
    while cycles.advance()? {
        let c = cycles.current().cycle;
        for change in cycles.changes() {
            apply_change(&mut rt, change).map_err(|what| ReplayError::Format {
                path: path.to_path_buf(),
                topic: TOPIC_CHANGE.into(),
                index: c,
                what,
            })?;
        }
        let samples: Vec<Option<InputSample<'_>>> = cycles
            .latest()
            .iter()
            .map(|s| s.as_ref().map(OwnedSample::as_sample))
            .collect();
        let c = cycles.current();
        let command = rt
            .step(c.time, &c.q, &samples)
            .map_err(|source| ReplayError::Cycle {
                path: path.to_path_buf(),
                cycle: c.cycle,
                source,
            })?;
        report.cycles += 1;
        let n = command.len().max(c.command.len());
        let differs = (0..n).find(|&j| {
            command.get(j).map(|v| v.to_bits()) != c.command.get(j).map(|v| v.to_bits())
        });
        if let Some(joint) = differs {
            report.first_mismatch = Some(Mismatch {
                cycle: c.cycle,
                time: c.time,
                joint,
                recorded: c.command.get(joint).copied().unwrap_or(f64::NAN),
                replayed: command.get(joint).copied().unwrap_or(f64::NAN),
            });
            break;
        }
    }
    Ok(report)
}

/// Apply one recorded change before its cycle, as the live run did.
fn apply_change(rt: &mut priostack_engine::cycle::Runtime, change: &Value) -> Result<(), String> {
    match change["kind"].as_str() {
        Some("swap") => {
            let (Some(path), Some(text)) = (change["path"].as_str(), change["text"].as_str())
            else {
                return Err("a swap without `path` and `text`".into());
            };
            let stack = Stack::from_str(text, Path::new(path)).map_err(|e| e.to_string())?;
            let next = priostack_plugin_host::runtime(stack).map_err(|e| e.to_string())?;
            // The old runtime (and its plugins) is dropped here.
            rt.swap(next).map(drop).map_err(|e| e.to_string())
        }
        Some("enable") => {
            let task = change["task"].as_u64().ok_or("an enable without `task`")? as usize;
            let on = change["on"].as_bool().ok_or("an enable without `on`")?;
            if rt.set_task_enabled(task, on) {
                Ok(())
            } else {
                Err(format!("no task {task}"))
            }
        }
        Some("stop") => {
            rt.request_stop();
            Ok(())
        }
        other => Err(format!("unknown change kind {other:?}")),
    }
}
