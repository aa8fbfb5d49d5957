//! `--foxglove [HOST:PORT]` and the view's channels in `--record`ings
//! (`docs/FOXGLOVE.md`): wiring `priostack_foxglove` to a control loop, to
//! the lockstep simulator, and to `sim-robot`'s plant.

use anyhow::{Context, Result};
use priostack_engine::config::{InputKind, Stack};
use priostack_engine::control::ControlLoop;
use priostack_engine::cycle::Runtime;
use priostack_engine::monitor::{self, CycleTimes, Names, Snapshot};
use priostack_engine::perception::{CalibrationFile, TofCalibration};
use priostack_engine::robot::{MeshSearch, RobotModel};
use priostack_foxglove::{
    PlantFrame, PoolTx, RecordOut, RecordSink, Statics, TofInput, View, ViewBox, ViewThread,
};
use priostack_record::{ForeignChannel, ForeignTap, Recorder, Recording};
use priostack_sim::Scene;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The view's options.
#[derive(clap::Args, Debug, Clone)]
pub struct FoxgloveArgs {
    /// Serve a live Foxglove view (WebSocket) on HOST:PORT; without a value
    /// on 127.0.0.1:8765 (docs/FOXGLOVE.md).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "")]
    pub foxglove: Option<String>,
    /// View messages per second (controller time), live and in recordings.
    #[arg(long, default_value_t = 30.0, value_name = "HZ")]
    pub foxglove_rate: f64,
}

impl FoxgloveArgs {
    fn address(&self) -> Result<Option<(String, u16)>> {
        self.foxglove
            .as_deref()
            .map(priostack_foxglove::parse_address)
            .transpose()
            .map_err(Into::into)
    }

    fn check_rate(&self) -> Result<()> {
        if !(self.foxglove_rate.is_finite() && self.foxglove_rate > 0.0) {
            anyhow::bail!(
                "--foxglove-rate {}: must be a positive number of messages per second",
                self.foxglove_rate
            );
        }
        Ok(())
    }
}

/// The scene's boxes as the view draws them.
pub fn boxes(scene: &Scene) -> Vec<ViewBox> {
    scene
        .boxes
        .iter()
        .map(|b| ViewBox::from_rpy(&b.name, b.center, b.half_extents, b.rpy))
        .collect()
}

/// Start the view, serving it live if asked.
fn view(args: &FoxgloveArgs, statics: Statics, out: Option<Box<dyn RecordOut>>) -> Result<View> {
    let mut view = View::new(statics);
    if let Some(out) = out {
        view.add_sink(RecordSink::new(out));
    }
    if let Some((host, port)) = args.address()? {
        let server = view.serve(&host, port)?;
        println!("foxglove: live view on {} (docs/FOXGLOVE.md)", server.url());
    }
    Ok(view)
}

/// A recording's tap as the view's record output.
struct TapOut(ForeignTap);

impl RecordOut for TapOut {
    fn channel(&self, topic: &str, message_encoding: &str, schema: (&str, &str, &[u8])) {
        self.0
            .channel(foreign_channel(topic, message_encoding, schema));
    }
    fn message(&self, topic: &str, log_time: u64, data: &[u8]) {
        self.0.message(topic, log_time, data);
    }
}

fn foreign_channel(
    topic: &str,
    message_encoding: &str,
    schema: (&str, &str, &[u8]),
) -> ForeignChannel {
    ForeignChannel {
        topic: topic.to_owned(),
        message_encoding: message_encoding.to_owned(),
        schema_name: schema.0.to_owned(),
        schema_encoding: schema.1.to_owned(),
        schema_data: schema.2.to_vec(),
    }
}

/// A control loop's view: a monitoring channel of its own at the view's
/// rate (the loop's hook) and the thread publishing it. `None` when there
/// is neither a live view nor a recording.
pub fn for_loop(
    args: &FoxgloveArgs,
    lp: &mut ControlLoop,
    recording: Option<&Recording>,
) -> Result<Option<ViewThread>> {
    args.check_rate()?;
    let tap = recording.and_then(Recording::foreign_tap);
    if args.foxglove.is_none() && tap.is_none() {
        return Ok(None);
    }
    let rt = lp.runtime();
    let out = tap.map(|t| Box::new(TapOut(t)) as Box<dyn RecordOut>);
    let view = view(args, Statics::of_runtime(rt), out)?;
    let (tx, rx) = monitor::channel(rt, args.foxglove_rate, 4);
    lp.add_hook(Box::new(tx));
    Ok(Some(ViewThread::of_monitor(view, rx)?))
}

/// What the lockstep view hands to `sim --record`'s writer.
enum Pending {
    Channel(ForeignChannel),
    Message(String, u64, Vec<u8>),
}

#[derive(Clone, Default)]
struct PendingOut(Arc<Mutex<Vec<Pending>>>);

impl RecordOut for PendingOut {
    fn channel(&self, topic: &str, message_encoding: &str, schema: (&str, &str, &[u8])) {
        if let Ok(mut p) = self.0.lock() {
            p.push(Pending::Channel(foreign_channel(
                topic,
                message_encoding,
                schema,
            )));
        }
    }
    fn message(&self, topic: &str, log_time: u64, data: &[u8]) {
        if let Ok(mut p) = self.0.lock() {
            p.push(Pending::Message(topic.to_owned(), log_time, data.to_vec()));
        }
    }
}

/// `priostack sim`'s view: published from the lockstep observer, every
/// `1/rate` of simulated time. With a live server the run is slowed to
/// real time, so the viewer sees it move as it would.
pub struct SimView {
    args: FoxgloveArgs,
    record: bool,
    boxes: Vec<ViewBox>,
    state: Option<SimViewState>,
    error: Option<anyhow::Error>,
}

struct SimViewState {
    view: View,
    snap: Snapshot,
    names: Names,
    every: u64,
    pending: PendingOut,
    started: Instant,
}

impl SimView {
    /// A view for `sim` (live if `--foxglove`, into the recording if
    /// `record`); `None` when neither.
    pub fn new(args: &FoxgloveArgs, record: bool, scene: &Scene) -> Result<Option<SimView>> {
        args.check_rate()?;
        args.address()?;
        Ok((args.foxglove.is_some() || record).then(|| SimView {
            args: args.clone(),
            record,
            boxes: boxes(scene),
            state: None,
            error: None,
        }))
    }

    /// Call from the observer after every cycle.
    pub fn observe(&mut self, rt: &Runtime, time: f64, q: &[f64]) {
        if self.error.is_some() {
            return;
        }
        if self.state.is_none() {
            let pending = PendingOut::default();
            let out = self
                .record
                .then(|| Box::new(pending.clone()) as Box<dyn RecordOut>);
            let statics = Statics::of_runtime(rt).with_boxes(self.boxes.clone());
            match view(&self.args, statics, out) {
                Ok(view) => {
                    self.state = Some(SimViewState {
                        view,
                        snap: Snapshot::for_runtime(rt),
                        names: Names::of(rt),
                        every: (1.0 / (rt.dt() * self.args.foxglove_rate)).round().max(1.0) as u64,
                        pending,
                        started: Instant::now(),
                    });
                }
                Err(e) => {
                    self.error = Some(e);
                    return;
                }
            }
        }
        let s = self.state.as_mut().expect("created above");
        if rt.cycles() % s.every != 1 && s.every != 1 {
            return;
        }
        s.snap.fill(rt, q, CycleTimes::default());
        if s.view.server().is_some() {
            let ahead = time - s.started.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead));
            }
        }
        s.view.publish_snapshot(&s.snap, &s.names);
    }

    /// Write what the view produced since the last call into `rec`.
    pub fn drain_into(&self, rec: &mut Recorder) -> Result<(), priostack_record::RecordError> {
        let Some(s) = &self.state else {
            return Ok(());
        };
        let pending = std::mem::take(&mut *s.pending.0.lock().expect("not poisoned"));
        for p in pending {
            match p {
                Pending::Channel(c) => rec.add_foreign_channel(&c)?,
                Pending::Message(topic, t, data) => rec.record_foreign(&topic, t, &data)?,
            }
        }
        Ok(())
    }

    /// The first error (a server that did not start).
    pub fn finish(self) -> Result<()> {
        match self.error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

/// `sim-robot`'s view: the plant's arm, boxes and raw ToF returns, from
/// frames its real-time loop fills at the view's rate.
pub struct PlantView {
    tx: PoolTx<PlantFrame>,
    every: u64,
    steps: u64,
    thread: ViewThread,
}

impl PlantView {
    /// Start it for `stack`'s robot (`model`) in `scene`; `None` without
    /// `--foxglove`.
    pub fn start(
        args: &FoxgloveArgs,
        stack: &Stack,
        model: &RobotModel,
        scene: &Scene,
    ) -> Result<Option<PlantView>> {
        args.check_rate()?;
        if args.foxglove.is_none() {
            return Ok(None);
        }
        let body = model
            .body(&MeshSearch::new(stack.robot.package_path.clone()))
            .with_context(|| format!("collision geometry of {}", stack.robot.urdf.display()))?;
        let mut statics = Statics::of_plant(
            model.clone(),
            body,
            &stack.robot.urdf,
            &stack.robot.package_path,
        )
        .with_boxes(boxes(scene));
        let mut geometry = Vec::new();
        let tof = stack
            .inputs
            .iter()
            .enumerate()
            .find(|(_, (_, i))| i.kind == InputKind::Tof);
        if let Some((index, (name, input))) = tof
            && let Some(path) = &input.calibration
        {
            let calib = TofCalibration::load(path, &|n: &str| model.link_index(n))
                .with_context(|| format!("ToF calibration {}", path.display()))?;
            statics.tof.push(TofInput {
                input: index,
                name: name.clone(),
                mounts: calib.sensors().iter().map(|s| (s.link, s.pose)).collect(),
            });
            geometry = calib
                .sensors()
                .iter()
                .map(|s| (s.zones, s.fov_deg))
                .collect();
        }
        let zones = geometry.iter().map(|(n, _)| n * n).sum();
        let view = view(args, statics, None)?.with_plant_zones(geometry);
        let (tx, rx) = priostack_foxglove::pool(4, || PlantFrame::new(model.dof(), zones));
        let every = (1.0 / (args.foxglove_rate / stack.robot.rate_hz))
            .round()
            .max(1.0) as u64;
        Ok(Some(PlantView {
            tx,
            every,
            steps: 0,
            thread: ViewThread::of_plant(view, rx)?,
        }))
    }

    /// Call once per plant step: every `every`-th fills a frame (no
    /// allocation, no waiting).
    pub fn step(&mut self, time: f64, q: &[f64], tof: Option<(&[u16], &[u8])>) {
        self.steps += 1;
        if self.steps % self.every == 1 || self.every == 1 {
            self.tx.offer(|f| f.fill(time, q, tof));
        }
    }

    /// Publish what is waiting and stop.
    pub fn finish(self) {
        drop(self.thread.finish());
    }
}
