//! Simulator frames through the engine's perception: the skin yields a contact
//! where the arm is pressed, the ToF ring yields the obstacle next to the elbow
//! and not the robot's own body.

use nalgebra::{Point3, Vector3};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::Cuboid;
use priostack_engine::perception::skin::{ContactExtractor, SkinParams};
use priostack_engine::perception::tof::{ObstacleExtractor, TofParams};
use priostack_engine::perception::{SkinCalibration, TactileFrameRef, TofCalibration, TofFrameRef};
use priostack_engine::robot::RobotModel;
use priostack_sim::{Scene, SceneBox, SimConfig, Simulator};

mod common;

fn load() -> (RobotModel, SkinCalibration, TofCalibration, Scene) {
    common::shipped()
}

#[test]
fn pressed_forearm_gives_one_contact_at_the_press() {
    let (model, skin, _, mut scene) = load();
    let start = scene.start_index("middle").unwrap();
    // Where taxel 300 is at the start pose, from the simulator itself (no box yet).
    let probe = Simulator::new(
        model.clone(),
        scene.clone(),
        Some(skin.clone()),
        None,
        start,
        SimConfig::default(),
    )
    .unwrap();
    let t = &skin.taxels()[300];
    let f = probe.kinematics().frames()[t.link];
    let p = f * Point3::from(t.position);
    let n = f.rotation * t.normal;
    // An axis-aligned 4 cm cube centred 17 mm out along the taxel normal: the taxel
    // (and its neighbours) lie inside it, a few millimetres deep.
    let depth = 0.003;
    let c = p + n * (0.02 - depth);
    scene.boxes = vec![SceneBox {
        name: "press".into(),
        center: [c.x, c.y, c.z],
        half_extents: [0.02; 3],
        rpy: [0.0; 3],
        stiffness: 1000.0,
    }];
    let sim = Simulator::new(
        model.clone(),
        scene,
        Some(skin.clone()),
        None,
        start,
        SimConfig::default(),
    )
    .unwrap();
    let mut ex = ContactExtractor::new(&skin, SkinParams::default());
    let mut out = ex.new_output();
    let frame = sim.tactile().unwrap();
    let k = ex
        .process(
            TactileFrameRef { raw: frame.data },
            sim.kinematics().frames(),
            &mut out,
        )
        .unwrap();
    assert_eq!(k, 1, "{out:?}");
    let contact = out[0];
    assert_eq!(
        contact.link as usize,
        model.link_index("panda_link5").unwrap()
    );
    let centroid = Point3::from(contact.point);
    assert!(
        (centroid - p).norm() < 0.02,
        "centroid {centroid} vs pressed taxel {p}"
    );
    // The force on the robot points into the body.
    assert!(
        Vector3::from(contact.normal).dot(&n) < -0.7,
        "{:?} vs {n}",
        contact.normal
    );
    assert!(
        contact.force > 400.0,
        "above the contact task's activation threshold: {}",
        contact.force
    );
}

#[test]
fn ring_sees_the_nearby_column_and_filters_the_arm() {
    let (model, _, tof, scene) = load();
    let start = scene.start_index("right").unwrap();
    let config = SimConfig {
        seed: 3,
        ..SimConfig::default()
    };
    let sim = Simulator::new(
        model.clone(),
        scene.clone(),
        None,
        Some(tof.clone()),
        start,
        config,
    )
    .unwrap();
    let params = TofParams {
        max_distance: 0.3,
        eps: 0.05,
        min_points: 3,
        self_filter_margin: 0.03,
    };
    let mut ex = ObstacleExtractor::new(&tof, params);
    let mut out = ex.new_output();
    let frame = sim.tof().unwrap();
    let k = ex
        .process(
            TofFrameRef {
                distance_mm: frame.distance_mm,
                status: frame.status,
            },
            sim.kinematics().frames(),
            &model
                .body(&priostack_engine::robot::MeshSearch::default())
                .unwrap(),
            &mut out,
        )
        .unwrap();
    assert!(k >= 1, "no obstacle seen from the right start");
    // Every cluster lies on a column's surface (not on the arm), one on the right column.
    let gap_to = |name: &str, c: &Point3<f64>| {
        let b = scene.boxes.iter().find(|b| b.name == name).unwrap();
        let iso = nalgebra::Isometry3::translation(b.center[0], b.center[1], b.center[2]);
        Cuboid::new(Vector3::from(b.half_extents)).distance_to_point(&iso, c, true)
    };
    let mut on_right = 0;
    for o in &out[..k] {
        let c = Point3::from(o.centroid);
        let (r, l) = (gap_to("right_column", &c), gap_to("left_column", &c));
        assert!(
            r.min(l) < 0.03,
            "obstacle at {c}: {r} m from the right column, {l} from the left"
        );
        on_right += usize::from(r < 0.03);
        let d = Vector3::from(o.distance).norm();
        assert!(d < 0.3, "{d}");
    }
    assert!(on_right >= 1, "{out:?}");
}
