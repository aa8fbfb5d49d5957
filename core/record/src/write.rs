//! Writing a recording: [`Recorder`] for in-thread use, [`CycleRecord`] to
//! hand a cycle to a recording thread.

use crate::format::{
    CycleMsg, F64, F64s, InputMsg, OwnedSample, change_schema, cycle_schema, input_schema,
    monitor_schema, stack_schema, status_str,
};
use crate::{FORMAT, TOPIC_CYCLE, TOPIC_INPUT_PREFIX, TOPIC_MONITOR, TOPIC_STACK};
use priostack_engine::cycle::{InputSample, Runtime, Status};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Creating or writing a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created.
    #[error("{path}: cannot create recording: {source}")]
    Create {
        /// The recording.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP writer failed (usually an I/O error).
    #[error("{path}: writing MCAP: {source}")]
    Mcap {
        /// The recording.
        path: PathBuf,
        /// Why.
        source: mcap::McapError,
    },
    /// `samples` does not have one entry per input of the recorded stack.
    #[error("{path}: cycle {cycle} got {got} samples but the stack declares {expected} inputs")]
    SampleCount {
        /// The recording.
        path: PathBuf,
        /// 1-based cycle being recorded.
        cycle: u64,
        /// Inputs declared.
        expected: usize,
        /// Samples given.
        got: usize,
    },
    /// The recording thread could not run or died.
    #[error("{path}: {message}")]
    Write {
        /// The recording.
        path: PathBuf,
        /// What happened.
        message: String,
    },
}

/// One cycle, owned, so the cycle thread can hand it to a recording thread
/// (through a bounded queue) and [`Recorder::write`] it there.
#[derive(Clone, Debug, PartialEq)]
pub struct CycleRecord {
    /// Cycle time, s.
    pub time: f64,
    /// Joint positions given to the cycle.
    pub q: Vec<f64>,
    /// The command it returned.
    pub command: Vec<f64>,
    /// Runtime status after the cycle.
    pub status: Status,
    /// Per input: the sample when it is new this cycle, else `None`.
    pub new_samples: Vec<Option<OwnedSample>>,
}

impl CycleRecord {
    /// Copy one cycle. Only samples whose sequence differs from
    /// `last_sequences` (one slot per input, `None` before the first sample,
    /// updated here) are copied. Allocates the copies: on a real-time thread,
    /// use it only where the design allows (or move the borrowed data out
    /// through a pool).
    pub fn capture(
        time: f64,
        q: &[f64],
        samples: &[Option<InputSample<'_>>],
        command: &[f64],
        status: Status,
        last_sequences: &mut [Option<u64>],
    ) -> CycleRecord {
        let new_samples = samples
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let s = s.as_ref()?;
                let last = last_sequences.get_mut(i)?;
                if *last == Some(s.sequence) {
                    return None;
                }
                *last = Some(s.sequence);
                Some(OwnedSample::from_sample(s))
            })
            .collect();
        CycleRecord {
            time,
            q: q.to_vec(),
            command: command.to_vec(),
            status,
            new_samples,
        }
    }
}

/// A channel written for another writer ([`Recorder::add_foreign_channel`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ForeignChannel {
    /// Topic.
    pub topic: String,
    /// Message encoding (`protobuf`, `json`).
    pub message_encoding: String,
    /// Schema name (`foxglove.FrameTransforms`).
    pub schema_name: String,
    /// Schema encoding (`protobuf`, `jsonschema`).
    pub schema_encoding: String,
    /// Schema data (a `FileDescriptorSet`, a JSON schema).
    pub schema_data: Vec<u8>,
}

/// Writes one MCAP recording of a runtime's cycles.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    cycle_channel: u16,
    monitor_channel: u16,
    change_channel: u16,
    input_channels: Vec<u16>,
    input_names: Vec<String>,
    last_sequences: Vec<Option<u64>>,
    sequences: BTreeMap<u16, u32>,
    cycles: u64,
    buf: Vec<u8>,
    /// Channels written for others (the Foxglove view), by topic.
    foreign: BTreeMap<String, u16>,
}

fn log_time(t: f64) -> u64 {
    // Saturating float → int cast; NaN becomes 0.
    (t * 1e9).round().max(0.0) as u64
}

impl Recorder {
    /// Create `path` and write the stack of `rt` (its text included).
    pub fn create(path: &Path, rt: &Runtime) -> Result<Recorder, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let mcap_err = |source| RecordError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .profile("priostack")
            .library(format!("priostack-record {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let mut schema =
            |name: &str, v: Value| writer.add_schema(name, "jsonschema", v.to_string().as_bytes());
        let stack_s = schema("priostack.stack", stack_schema()).map_err(mcap_err)?;
        let cycle_s = schema("priostack.cycle", cycle_schema()).map_err(mcap_err)?;
        let input_s = schema("priostack.input_sample", input_schema()).map_err(mcap_err)?;
        let monitor_s = schema("priostack.monitor", monitor_schema()).map_err(mcap_err)?;
        let change_s = schema("priostack.change", change_schema()).map_err(mcap_err)?;
        let meta = BTreeMap::new();
        let stack_c = writer
            .add_channel(stack_s, TOPIC_STACK, "json", &meta)
            .map_err(mcap_err)?;
        let cycle_channel = writer
            .add_channel(cycle_s, TOPIC_CYCLE, "json", &meta)
            .map_err(mcap_err)?;
        let monitor_channel = writer
            .add_channel(monitor_s, TOPIC_MONITOR, "json", &meta)
            .map_err(mcap_err)?;
        let change_channel = writer
            .add_channel(change_s, crate::TOPIC_CHANGE, "json", &meta)
            .map_err(mcap_err)?;
        let input_names: Vec<String> = rt.input_names().map(str::to_owned).collect();
        let mut input_channels = Vec::with_capacity(input_names.len());
        let mut inputs = Vec::with_capacity(input_names.len());
        for (name, kind) in input_names.iter().zip(rt.input_kinds()) {
            let topic = format!("{TOPIC_INPUT_PREFIX}{name}");
            let mut meta = BTreeMap::new();
            meta.insert("kind".to_owned(), kind.as_str().to_owned());
            input_channels.push(
                writer
                    .add_channel(input_s, &topic, "json", &meta)
                    .map_err(mcap_err)?,
            );
            inputs.push(json!({"name": name, "kind": kind.as_str(), "topic": topic}));
        }
        let mut stack = priostack_engine::monitor::stack_json(rt);
        stack["record"] = json!({
            "format": FORMAT,
            "dir": rt.stack().dir.display().to_string(),
            "inputs": inputs,
        });
        let mut rec = Recorder {
            path: path.to_path_buf(),
            writer,
            cycle_channel,
            monitor_channel,
            change_channel,
            input_channels,
            last_sequences: vec![None; input_names.len()],
            input_names,
            sequences: BTreeMap::new(),
            cycles: 0,
            buf: Vec::with_capacity(4096),
            foreign: BTreeMap::new(),
        };
        rec.buf = stack.to_string().into_bytes();
        rec.put(stack_c, log_time(rt.time()))?;
        Ok(rec)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Cycles recorded so far.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Write `self.buf` as one message on `channel`.
    fn put(&mut self, channel: u16, time: u64) -> Result<(), RecordError> {
        let seq = self.sequences.entry(channel).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time: time,
            publish_time: time,
        };
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| self.mcap_err(e))
    }

    fn put_json(
        &mut self,
        channel: u16,
        time: u64,
        body: &impl serde::Serialize,
    ) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, body).expect("JSON of in-memory values");
        self.put(channel, time)
    }

    fn put_cycle(
        &mut self,
        time: f64,
        q: &[f64],
        command: &[f64],
        status: Status,
    ) -> Result<(), RecordError> {
        let msg = CycleMsg {
            cycle: self.cycles,
            time: F64(time),
            q: F64s(q),
            command: F64s(command),
            status: status_str(status),
        };
        self.put_json(self.cycle_channel, log_time(time), &msg)
    }

    /// Record one cycle: the samples that are new (by sequence) on their
    /// input channels, then the cycle itself.
    pub fn record_cycle(
        &mut self,
        time: f64,
        q: &[f64],
        samples: &[Option<InputSample<'_>>],
        command: &[f64],
        status: Status,
    ) -> Result<(), RecordError> {
        self.check_count(samples.len())?;
        self.cycles += 1;
        let t = log_time(time);
        for (i, s) in samples.iter().enumerate() {
            let Some(s) = s else { continue };
            if self.last_sequences[i] == Some(s.sequence) {
                continue;
            }
            self.last_sequences[i] = Some(s.sequence);
            let name = std::mem::take(&mut self.input_names[i]);
            let r = self.put_json(
                self.input_channels[i],
                t,
                &InputMsg::new(self.cycles, &name, s),
            );
            self.input_names[i] = name;
            r?;
        }
        self.put_cycle(time, q, command, status)
    }

    /// Record a cycle captured with [`CycleRecord::capture`].
    pub fn write(&mut self, rec: &CycleRecord) -> Result<(), RecordError> {
        self.check_count(rec.new_samples.len())?;
        self.cycles += 1;
        let t = log_time(rec.time);
        for (i, s) in rec.new_samples.iter().enumerate() {
            let Some(s) = s else { continue };
            self.last_sequences[i] = Some(s.sequence);
            let name = std::mem::take(&mut self.input_names[i]);
            let r = self.put_json(
                self.input_channels[i],
                t,
                &InputMsg::new(self.cycles, &name, &s.as_sample()),
            );
            self.input_names[i] = name;
            r?;
        }
        self.put_cycle(rec.time, &rec.q, &rec.command, rec.status)
    }

    fn check_count(&self, got: usize) -> Result<(), RecordError> {
        if got == self.input_names.len() {
            return Ok(());
        }
        Err(RecordError::SampleCount {
            path: self.path.clone(),
            cycle: self.cycles + 1,
            expected: self.input_names.len(),
            got,
        })
    }

    /// Record one monitoring state (for example [`Snapshot::to_json`](priostack_engine::monitor::Snapshot::to_json)).
    pub fn record_monitor(&mut self, time: f64, state: &Value) -> Result<(), RecordError> {
        self.put_json(self.monitor_channel, log_time(time), state)
    }

    /// Record one change from outside the cycle (see the crate docs).
    pub fn record_change(&mut self, time: f64, change: &Value) -> Result<(), RecordError> {
        self.put_json(self.change_channel, log_time(time), change)
    }

    /// Add a channel that another writer's messages go to (the Foxglove
    /// view's channels, `docs/FOXGLOVE.md`), with its schema. A topic this
    /// file already has is left as it is, and its messages from
    /// [`record_foreign`](Self::record_foreign) are ignored: priostack's own
    /// channels keep their one writer.
    pub fn add_foreign_channel(&mut self, channel: &ForeignChannel) -> Result<(), RecordError> {
        let own = [
            crate::TOPIC_STACK,
            crate::TOPIC_CYCLE,
            crate::TOPIC_CHANGE,
            crate::TOPIC_MONITOR,
        ];
        if own.contains(&channel.topic.as_str())
            || channel.topic.starts_with(crate::TOPIC_INPUT_PREFIX)
            || self.foreign.contains_key(&channel.topic)
        {
            return Ok(());
        }
        let schema = self
            .writer
            .add_schema(
                &channel.schema_name,
                &channel.schema_encoding,
                &channel.schema_data,
            )
            .map_err(|e| self.mcap_err(e))?;
        let id = self
            .writer
            .add_channel(
                schema,
                &channel.topic,
                &channel.message_encoding,
                &BTreeMap::new(),
            )
            .map_err(|e| self.mcap_err(e))?;
        self.foreign.insert(channel.topic.clone(), id);
        Ok(())
    }

    /// Write one message on a channel added with
    /// [`add_foreign_channel`](Self::add_foreign_channel) (log time in ns);
    /// a topic never added is ignored.
    pub fn record_foreign(
        &mut self,
        topic: &str,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let Some(&id) = self.foreign.get(topic) else {
            return Ok(());
        };
        self.buf.clear();
        self.buf.extend_from_slice(data);
        self.put(id, log_time)
    }

    /// Write the summary and close the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        Ok(())
    }
}
