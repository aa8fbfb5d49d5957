//! nalgebra → Foxglove message pieces, and the collision geometry as scene
//! primitives.

use foxglove::messages::{
    Color, CylinderPrimitive, Point3 as FgPoint3, Pose, Quaternion, SceneEntity, SpherePrimitive,
    Timestamp, TriangleListPrimitive, Vector3 as FgVector3,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use priostack_engine::robot::{Body, RobotModel};

/// A Foxglove timestamp from ns.
pub(crate) fn stamp(ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32,
        (ns % 1_000_000_000) as u32,
    ))
}

/// Controller seconds → ns (negative and NaN clamp to 0, as the recording's
/// log times, `core/record/src/write.rs`).
pub(crate) fn ns(t: f64) -> u64 {
    (t * 1e9).round().max(0.0) as u64
}

pub(crate) fn vector(v: &Vector3<f64>) -> FgVector3 {
    FgVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

pub(crate) fn point(p: &Point3<f64>) -> FgPoint3 {
    FgPoint3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

pub(crate) fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

pub(crate) fn pose(iso: &Isometry3<f64>) -> Option<Pose> {
    Some(Pose {
        position: Some(vector(&iso.translation.vector)),
        orientation: Some(quaternion(&iso.rotation)),
    })
}

pub(crate) fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// A pose at `p` whose +x axis points along `dir` (arrows, cylinders).
pub(crate) fn pose_along(p: &Point3<f64>, dir: &Vector3<f64>, axis: &Vector3<f64>) -> Option<Pose> {
    let rot = UnitQuaternion::rotation_between(axis, dir).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI)
    });
    pose(&Isometry3::from_parts(Translation3::from(p.coords), rot))
}

const BODY_COLOR: (f64, f64, f64, f64) = (0.55, 0.6, 0.7, 0.35);

/// One entity per piece of `body`, in its link's frame (`frame_locked`,
/// so it moves with the link's transform).
pub(crate) fn body_entities(model: &RobotModel, body: &Body, time: u64) -> Vec<SceneEntity> {
    let (r, g, b, a) = BODY_COLOR;
    let link = |l: usize| model.link_names().get(l).cloned().unwrap_or_default();
    let mut out = Vec::with_capacity(body.capsules.len() + body.hulls.len());
    for c in &body.capsules {
        let axis = c.b - c.a;
        let len = axis.norm();
        let mid = Point3::from((c.a + c.b) / 2.0);
        let d = 2.0 * c.radius;
        let sphere = |at: &Vector3<f64>| SpherePrimitive {
            pose: pose(&Isometry3::translation(at.x, at.y, at.z)),
            size: Some(FgVector3 { x: d, y: d, z: d }),
            color: color(r, g, b, a),
        };
        let mut e = entity(time, &link(c.link), &format!("body/{}", out.len()));
        if len > 1e-9 {
            e.cylinders.push(CylinderPrimitive {
                // Foxglove's cylinder runs along its pose's z.
                pose: pose_along(&mid, &axis, &Vector3::z()),
                size: Some(FgVector3 { x: d, y: d, z: len }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: color(r, g, b, a),
            });
        }
        e.spheres.push(sphere(&c.a));
        e.spheres.push(sphere(&c.b));
        out.push(e);
    }
    for h in &body.hulls {
        let (vertices, faces) = h.shape().to_trimesh();
        let mut e = entity(time, &link(h.link), &format!("body/{}", out.len()));
        e.triangles.push(TriangleListPrimitive {
            pose: pose(&Isometry3::identity()),
            points: faces
                .iter()
                .flat_map(|f| f.iter().map(|&i| point(&vertices[i as usize])))
                .collect(),
            color: color(r, g, b, a),
            colors: Vec::new(),
            indices: Vec::new(),
        });
        out.push(e);
    }
    out
}

/// An empty entity that lives until replaced or deleted.
pub(crate) fn entity(time: u64, frame: &str, id: &str) -> SceneEntity {
    SceneEntity {
        timestamp: stamp(time),
        frame_id: frame.to_owned(),
        id: id.to_owned(),
        lifetime: None,
        frame_locked: true,
        ..SceneEntity::default()
    }
}
