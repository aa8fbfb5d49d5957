//! A snapshot (or a plant's frame) → the view's messages, on its channels
//! of one SDK context (`docs/FOXGLOVE.md` lists them). Runs off the control
//! thread: it computes forward kinematics and allocates freely.

use crate::geometry::{
    body_entities, color, entity, ns, point, pose, pose_along, quaternion, stamp, vector,
};
use crate::statics::{Statics, v3};
use crate::{LiveServer, ViewError};
use foxglove::messages::{
    ArrowPrimitive, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive,
    PackedElementField, PointCloud, SceneEntityDeletion, SceneUpdate, TextPrimitive,
    Vector3 as FgVector3, line_primitive, packed_element_field::NumericType, scene_entity_deletion,
};
use foxglove::{Channel, ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};
use nalgebra::{Isometry3, Point3, Vector3};
use priostack_engine::monitor::{Names, Snapshot, TofPoint};
use priostack_engine::perception::{ZoneFate, zone_point};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A ToF point's `fate` on the wire (`docs/FOXGLOVE.md`): perception's
/// [`ZoneFate`] code, or 5 for a plant's raw return, which nothing classified.
fn fate_code(fate: Option<ZoneFate>) -> u8 {
    fate.map_or(5, |f| f as u8)
}

/// The colour of a fate code, RGBA.
fn fate_rgba(code: u8) -> [u8; 4] {
    match code {
        0 => [40, 200, 60, 255],
        1 => [230, 210, 40, 255],
        2 => [140, 140, 140, 160],
        3 => [60, 110, 230, 255],
        4 => [220, 40, 40, 200],
        _ => [240, 240, 240, 255],
    }
}

/// What a plant without a controller shows (`sim-robot`): its joint
/// positions and raw ToF returns. Buffers sized at start-up by
/// [`PlantFrame::new`], so a real-time loop can fill one without allocating.
#[derive(Clone, Debug)]
pub struct PlantFrame {
    /// Simulated time, s.
    pub time: f64,
    /// Joint positions.
    pub q: Vec<f64>,
    /// The last ToF frame: per zone, distance (mm) and status.
    pub tof_distance_mm: Vec<u16>,
    /// See `tof_distance_mm`.
    pub tof_status: Vec<u8>,
}

impl PlantFrame {
    /// Room for `dof` joints and `zones` ToF zones.
    pub fn new(dof: usize, zones: usize) -> PlantFrame {
        PlantFrame {
            time: 0.0,
            q: Vec::with_capacity(dof),
            tof_distance_mm: Vec::with_capacity(zones),
            tof_status: Vec::with_capacity(zones),
        }
    }

    /// Copy into the buffers (never grows them).
    pub fn fill(&mut self, time: f64, q: &[f64], tof: Option<(&[u16], &[u8])>) {
        self.time = time;
        self.q.clear();
        self.q.extend(q.iter().take(self.q.capacity()));
        self.tof_distance_mm.clear();
        self.tof_status.clear();
        if let Some((d, s)) = tof {
            let room = self.tof_distance_mm.capacity();
            self.tof_distance_mm.extend(d.iter().take(room));
            self.tof_status.extend(s.iter().take(room));
        }
    }
}

/// Zone geometry of a plant's ToF sensors (its calibration): per sensor,
/// zones per side and field of view, in frame order.
pub type ZoneGeometry = Vec<(usize, f64)>;

const TASK_SCHEMA: &str = "priostack.task";
const AGE_SCHEMA: &str = "priostack.input_age";
const MONITOR_TOPIC: &str = "/priostack/monitor";
const MONITOR_SCHEMA: &str = "priostack.monitor";
/// ROS 2's name: the 3D panel's URDF layer reads `/robot_description` of it.
const DESCRIPTION_SCHEMA: &str = "std_msgs/msg/String";

/// How often the static channels go out while a live server runs.
const STATICS_EVERY: Duration = Duration::from_secs(1);

/// Bytes per ToF point: x, y, z (f32), r, g, b, a, fate (u8).
const POINT_STRIDE: usize = 17;

/// The view's channels and what it needs to fill them.
pub struct View {
    ctx: Arc<Context>,
    statics: Statics,
    kin: priostack_engine::robot::Kinematics,
    tf: Channel<FrameTransforms>,
    body: Channel<SceneUpdate>,
    scene: Channel<SceneUpdate>,
    obstacles: Channel<SceneUpdate>,
    contacts: Channel<SceneUpdate>,
    tof: BTreeMap<usize, Channel<PointCloud>>,
    json: BTreeMap<String, Arc<RawChannel>>,
    server: Option<LiveServer>,
    statics_sent: Option<Instant>,
    plant_zones: ZoneGeometry,
    published: u64,
    sinks: Vec<foxglove::SinkId>,
}

impl View {
    /// A view of `statics` on a fresh context (add sinks with
    /// [`View::add_sink`], or serve it, before the first publish).
    pub fn new(statics: Statics) -> View {
        let ctx = Context::new();
        let typed = |topic: &str| ChannelBuilder::new(topic).context(&ctx);
        let tof = statics
            .tof
            .iter()
            .map(|t| {
                (
                    t.input,
                    typed(&format!("/priostack/tof/{}", t.name)).build::<PointCloud>(),
                )
            })
            .collect();
        let mut view = View {
            kin: priostack_engine::robot::Kinematics::new(&statics.model),
            tf: typed("/tf").build(),
            body: typed("/priostack/body").build(),
            scene: typed("/priostack/scene").build(),
            obstacles: typed("/priostack/obstacles").build(),
            contacts: typed("/priostack/contacts").build(),
            tof,
            json: BTreeMap::new(),
            server: None,
            statics_sent: None,
            plant_zones: Vec::new(),
            published: 0,
            sinks: Vec::new(),
            statics,
            ctx,
        };
        // Advertised from the start, so a viewer can subscribe before the
        // first snapshot.
        for task in view.statics.tasks.clone() {
            view.json_channel(&format!("/priostack/task/{task}"), TASK_SCHEMA);
        }
        for input in view.statics.inputs.clone() {
            view.json_channel(&format!("/priostack/age/{input}"), AGE_SCHEMA);
        }
        view.json_channel(MONITOR_TOPIC, MONITOR_SCHEMA);
        view
    }

    /// The SDK context the channels live in.
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// Add a sink (a recording's): it receives every channel and message,
    /// and is removed when the view is dropped, so that whatever it holds
    /// (a recording's queue) is released with the view.
    pub fn add_sink(&mut self, sink: Arc<dyn foxglove::Sink>) {
        self.sinks.push(sink.id());
        self.ctx.add_sink(sink);
    }

    /// Serve the view live on `host:port`, with the URDF's meshes as assets.
    pub fn serve(&mut self, host: &str, port: u16) -> Result<&LiveServer, ViewError> {
        let assets = self.statics.urdf.as_ref().map(|(_, a)| a.clone());
        Ok(self
            .server
            .insert(LiveServer::start(&self.ctx, host, port, assets)?))
    }

    /// The live server, if one was started.
    pub fn server(&self) -> Option<&LiveServer> {
        self.server.as_ref()
    }

    /// A plant's ToF input, for [`View::publish_plant`]: its statics entry
    /// must be in `statics.tof`; `zones` is its sensors' zone geometry.
    pub fn with_plant_zones(mut self, zones: ZoneGeometry) -> View {
        self.plant_zones = zones;
        self
    }

    /// Messages published so far (one per [`View::publish_snapshot`] or
    /// [`View::publish_plant`]).
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Everything a controller's snapshot shows.
    pub fn publish_snapshot(&mut self, snap: &Snapshot, names: &Names) {
        let t = ns(snap.time);
        self.begin(t);
        self.publish_tf(t, &snap.q);
        for (input, cloud) in &self.tof {
            let points = snap.tof_points.iter().filter(|p| p.input == *input);
            let msg = point_cloud(
                t,
                self.statics.model.link_names()[0].as_str(),
                points.map(|p: &TofPoint| (Point3::from(p.point), fate_code(Some(p.fate)))),
            );
            cloud.log_with_meta(&msg, at(t));
        }
        self.publish_obstacles(t, snap);
        self.publish_contacts(t, snap);
        for (i, task) in snap.tasks.iter().enumerate() {
            let name = names.tasks.get(i).map_or("?", |n| n.0.as_str());
            let v = json!({
                "time": snap.time,
                "priority": i + 1,
                "activation": finite(task.activation),
                "rank": task.stats.rank,
                "rows": task.rows,
                "residual": finite(task.residual),
                "task_residual": finite(task.stats.residual),
                "min_singular": finite(task.stats.min_singular),
                "weight": finite(task.weight),
                "ran": task.ran,
                "disabled": task.disabled,
            });
            self.log_json(&format!("/priostack/task/{name}"), TASK_SCHEMA, t, &v);
        }
        for (i, stale) in snap.stale.iter().enumerate() {
            let name = names.inputs.get(i).map_or("?", |n| n.0.as_str());
            let mut v = json!({"time": snap.time, "stale": stale});
            if let Some(a) = snap.ages.get(i) {
                v["p50_ms"] = finite(a.p50_ms);
                v["p99_ms"] = finite(a.p99_ms);
                v["max_ms"] = finite(a.max_ms);
                v["count"] = json!(a.count);
            }
            self.log_json(&format!("/priostack/age/{name}"), AGE_SCHEMA, t, &v);
        }
        let state = snap.to_json(names);
        self.log_json(MONITOR_TOPIC, MONITOR_SCHEMA, t, &state);
        self.published += 1;
    }

    /// Everything a plant's frame shows: the arm and its raw ToF returns.
    pub fn publish_plant(&mut self, frame: &PlantFrame) {
        let t = ns(frame.time);
        self.begin(t);
        self.publish_tf(t, &frame.q);
        let frames = self.kin.frames().to_vec();
        let base = self.statics.model.link_names()[0].clone();
        if let (Some(tof), Some(cloud)) = (self.statics.tof.first(), self.tof.values().next()) {
            let mut points = Vec::with_capacity(frame.tof_distance_mm.len());
            let mut z = 0;
            for ((link, mount), (zones, fov)) in tof.mounts.iter().zip(&self.plant_zones) {
                let pose = frames[*link] * mount;
                for i in 0..*zones {
                    for j in 0..*zones {
                        let (Some(d), Some(s)) =
                            (frame.tof_distance_mm.get(z), frame.tof_status.get(z))
                        else {
                            break;
                        };
                        let d = f64::from(*d) * 1e-3;
                        let p = pose * Point3::from(zone_point(*zones, *fov, i, j, d));
                        let fate = fate_code(
                            (!priostack_engine::perception::tof_status_is_valid(*s))
                                .then_some(ZoneFate::Invalid),
                        );
                        points.push((p, fate));
                        z += 1;
                    }
                }
            }
            cloud.log_with_meta(&point_cloud(t, &base, points.into_iter()), at(t));
        }
        self.published += 1;
    }

    /// Statics when due, and the live clock.
    fn begin(&mut self, t: u64) {
        let due = match self.statics_sent {
            None => true,
            Some(at) => self.server.is_some() && at.elapsed() >= STATICS_EVERY,
        };
        if due {
            self.statics_sent = Some(Instant::now());
            self.publish_statics(t);
        }
        if let Some(s) = &self.server {
            s.broadcast_time(t);
        }
    }

    fn publish_statics(&mut self, t: u64) {
        if let Some((urdf, _)) = &self.statics.urdf {
            let v = json!({ "data": urdf });
            self.log_json("/robot_description", DESCRIPTION_SCHEMA, t, &v);
        }
        let body = body_entities(&self.statics.model, &self.statics.body, t);
        self.body.log_with_meta(
            &SceneUpdate {
                deletions: Vec::new(),
                entities: body,
            },
            at(t),
        );
        if !self.statics.boxes.is_empty() {
            let base = self.statics.model.link_names()[0].as_str();
            let entities = self
                .statics
                .boxes
                .iter()
                .map(|b| {
                    let mut e = entity(t, base, &format!("box/{}", b.name));
                    let h = b.half_extents;
                    e.cubes.push(CubePrimitive {
                        pose: pose(&Isometry3::from_parts(v3(b.center).into(), b.rotation)),
                        size: Some(FgVector3 {
                            x: 2.0 * h[0],
                            y: 2.0 * h[1],
                            z: 2.0 * h[2],
                        }),
                        color: color(0.72, 0.5, 0.3, 0.45),
                    });
                    e
                })
                .collect();
            self.scene.log_with_meta(
                &SceneUpdate {
                    deletions: Vec::new(),
                    entities,
                },
                at(t),
            );
        }
    }

    /// Every link from its parent, every ToF sensor from its link.
    fn publish_tf(&mut self, t: u64, q: &[f64]) {
        let model = &self.statics.model;
        if q.len() != model.dof() || q.iter().any(|v| !v.is_finite()) {
            return;
        }
        self.kin.update(model, q);
        let frames = self.kin.frames();
        let names = model.link_names();
        let mut transforms = Vec::with_capacity(names.len() + 16);
        let transform = |parent: &str, child: &str, rel: &Isometry3<f64>| FrameTransform {
            timestamp: stamp(t),
            parent_frame_id: parent.to_owned(),
            child_frame_id: child.to_owned(),
            translation: Some(vector(&rel.translation.vector)),
            rotation: Some(quaternion(&rel.rotation)),
        };
        for l in 1..names.len() {
            let Some(p) = model.link_parent(l) else {
                continue;
            };
            let rel = frames[p].inverse() * frames[l];
            transforms.push(transform(&names[p], &names[l], &rel));
        }
        for tof in &self.statics.tof {
            for (s, (link, mount)) in tof.mounts.iter().enumerate() {
                transforms.push(transform(
                    &names[*link],
                    &Statics::tof_frame(&tof.name, s),
                    mount,
                ));
            }
        }
        self.tf
            .log_with_meta(&FrameTransforms { transforms }, at(t));
    }

    fn publish_obstacles(&mut self, t: u64, snap: &Snapshot) {
        let base = self.statics.model.link_names()[0].as_str();
        let mut entities = Vec::new();
        for (input, k, o) in numbered(&snap.obstacles) {
            // The cluster's points: the kept points of this input labelled k.
            let (mut lo, mut hi) = (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            );
            let kept = snap.tof_points.iter().filter(|p| {
                p.input == input && matches!(p.fate, ZoneFate::Obstacle | ZoneFate::Noise)
            });
            let labels = self.labels_of(snap, input);
            for (p, l) in kept.zip(labels) {
                if l == k as i32 {
                    lo = lo.inf(&v3(p.point));
                    hi = hi.sup(&v3(p.point));
                }
            }
            let c = v3(o.centroid);
            if !lo.x.is_finite() {
                (lo, hi) = (c, c);
            }
            let size = (hi - lo).map(|s| s.max(0.01));
            let mid = (hi + lo) / 2.0;
            let d = v3(o.distance).norm();
            let name = self.statics.inputs.get(input).map_or("?", String::as_str);
            let mut e = entity(t, base, &format!("obstacle/{name}/{k}"));
            e.cubes.push(CubePrimitive {
                pose: pose(&Isometry3::translation(mid.x, mid.y, mid.z)),
                size: Some(vector(&size)),
                color: color(0.95, 0.45, 0.1, 0.5),
            });
            e.lines.push(LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                pose: pose(&Isometry3::identity()),
                thickness: 2.0,
                scale_invariant: true,
                points: vec![
                    point(&Point3::from(o.sensor_position)),
                    point(&Point3::from(c)),
                ],
                color: color(0.95, 0.45, 0.1, 1.0),
                colors: Vec::new(),
                indices: Vec::new(),
            });
            e.texts.push(TextPrimitive {
                pose: pose(&Isometry3::translation(c.x, c.y, c.z + size.z / 2.0 + 0.02)),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: color(1.0, 1.0, 1.0, 1.0),
                text: format!("{d:.3} m"),
            });
            entities.push(e);
        }
        self.obstacles
            .log_with_meta(&replace_all(t, entities), at(t));
    }

    /// The DBSCAN labels of `input`'s kept points, in `tof_points` order.
    fn labels_of<'s>(&self, snap: &'s Snapshot, input: usize) -> impl Iterator<Item = i32> + 's {
        // `tof_labels` concatenates the inputs' labels in input order.
        let before: usize = snap
            .tof_points
            .iter()
            .filter(|p| p.input < input && matches!(p.fate, ZoneFate::Obstacle | ZoneFate::Noise))
            .count();
        snap.tof_labels.iter().skip(before).copied()
    }

    fn publish_contacts(&mut self, t: u64, snap: &Snapshot) {
        let base = self.statics.model.link_names()[0].as_str();
        let mut entities = Vec::new();
        for (input, k, c) in numbered(&snap.contacts) {
            let per_newton = self.statics.counts_per_newton.get(input).copied().flatten();
            let newtons = per_newton.map_or(c.force / 100.0, |k| c.force / k);
            let n = v3(c.normal);
            if !(n.norm() > 0.0 && newtons.is_finite()) {
                continue;
            }
            let n = n.normalize();
            let len = (0.02 * newtons).clamp(0.01, 0.3);
            let head = Point3::from(c.point);
            let tail = head + n * len;
            let name = self.statics.inputs.get(input).map_or("?", String::as_str);
            let mut e = entity(t, base, &format!("contact/{name}/{k}"));
            e.arrows.push(ArrowPrimitive {
                pose: pose_along(&tail, &(-n), &Vector3::x()),
                shaft_length: len * 0.75,
                shaft_diameter: 0.006,
                head_length: len * 0.25,
                head_diameter: 0.015,
                color: color(0.9, 0.1, 0.6, 1.0),
            });
            e.texts.push(TextPrimitive {
                pose: pose(&Isometry3::translation(tail.x, tail.y, tail.z + 0.02)),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: color(1.0, 1.0, 1.0, 1.0),
                text: match per_newton {
                    Some(_) => format!("{newtons:.1} N"),
                    None => format!("{:.0} counts", c.force),
                },
            });
            entities.push(e);
        }
        self.contacts
            .log_with_meta(&replace_all(t, entities), at(t));
    }

    fn log_json(&mut self, topic: &str, schema: &str, t: u64, v: &Value) {
        self.json_channel(topic, schema)
            .log_with_meta(v.to_string().as_bytes(), at(t));
    }

    /// The JSON channel of `topic`, made on first use.
    fn json_channel(&mut self, topic: &str, schema: &str) -> &Arc<RawChannel> {
        let ctx = &self.ctx;
        self.json.entry(topic.to_owned()).or_insert_with(|| {
            let schema_text = json_schema(schema).to_string();
            ChannelBuilder::new(topic)
                .context(ctx)
                .message_encoding("json")
                .schema(Schema::new(schema, "jsonschema", schema_text.into_bytes()))
                .build_raw()
                .expect("a JSON channel with a schema is valid")
        })
    }
}

impl Drop for View {
    fn drop(&mut self) {
        for id in self.sinks.drain(..) {
            self.ctx.remove_sink(id);
        }
    }
}

/// The JSON schema (draft 2020-12) of a JSON channel, by schema name.
fn json_schema(name: &str) -> Value {
    let number = json!({"type": ["number", "null"]});
    let (properties, required): (Value, &[&str]) = match name {
        TASK_SCHEMA => (
            json!({
                "time": {"type": "number"}, "priority": {"type": "integer"},
                "activation": number, "rank": {"type": "integer"}, "rows": {"type": "integer"},
                "residual": number, "task_residual": number, "min_singular": number,
                "weight": number, "ran": {"type": "boolean"}, "disabled": {"type": "boolean"},
            }),
            &[
                "time",
                "priority",
                "activation",
                "rank",
                "rows",
                "residual",
                "weight",
                "ran",
                "disabled",
            ],
        ),
        AGE_SCHEMA => (
            json!({
                "time": {"type": "number"}, "stale": {"type": "boolean"},
                "p50_ms": number, "p99_ms": number, "max_ms": number, "count": {"type": "integer"},
            }),
            &["time", "stale"],
        ),
        DESCRIPTION_SCHEMA => (json!({"data": {"type": "string"}}), &["data"]),
        // The monitoring state, `docs/MONITORING.md`.
        _ => (
            json!({"schema": {"type": "string"}, "time": number, "cycle": {"type": "integer"},
                   "status": {"type": "string"}}),
            &["schema", "time", "cycle", "status"],
        ),
    };
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": name,
        "type": "object",
        "properties": properties,
        "required": required,
    })
}

/// `(input, item)` pairs with each item's index among its input's: the `k`
/// of the entity ids `obstacle/<input>/<k>` and `contact/<input>/<k>`.
fn numbered<T>(items: &[(usize, T)]) -> impl Iterator<Item = (usize, usize, &T)> {
    let mut next: BTreeMap<usize, usize> = BTreeMap::new();
    items.iter().map(move |(input, item)| {
        let k = next.entry(*input).or_insert(0);
        *k += 1;
        (*input, *k - 1, item)
    })
}

fn at(t: u64) -> PartialMetadata {
    PartialMetadata { log_time: Some(t) }
}

fn finite(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// A scene update that deletes every earlier entity of its topic first.
fn replace_all(t: u64, entities: Vec<foxglove::messages::SceneEntity>) -> SceneUpdate {
    SceneUpdate {
        deletions: vec![SceneEntityDeletion {
            timestamp: stamp(t),
            r#type: scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }],
        entities,
    }
}

/// The documented point layout: x, y, z float32; red, green, blue, alpha,
/// fate uint8.
fn point_cloud(t: u64, frame: &str, points: impl Iterator<Item = (Point3<f64>, u8)>) -> PointCloud {
    let mut data = Vec::new();
    for (p, fate) in points {
        if !p.coords.iter().all(|x| x.is_finite()) {
            continue;
        }
        for x in [p.x, p.y, p.z] {
            data.extend_from_slice(&(x as f32).to_le_bytes());
        }
        data.extend_from_slice(&fate_rgba(fate));
        data.push(fate);
    }
    let field = |name: &str, offset: u32, ty: NumericType| PackedElementField {
        name: name.to_owned(),
        offset,
        r#type: ty as i32,
    };
    PointCloud {
        timestamp: stamp(t),
        frame_id: frame.to_owned(),
        pose: pose(&Isometry3::identity()),
        point_stride: POINT_STRIDE as u32,
        fields: vec![
            field("x", 0, NumericType::Float32),
            field("y", 4, NumericType::Float32),
            field("z", 8, NumericType::Float32),
            field("red", 12, NumericType::Uint8),
            field("green", 13, NumericType::Uint8),
            field("blue", 14, NumericType::Uint8),
            field("alpha", 15, NumericType::Uint8),
            field("fate", 16, NumericType::Uint8),
        ],
        data: data.into(),
    }
}
