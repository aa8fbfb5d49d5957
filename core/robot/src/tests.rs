use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

fn panda_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/robots/panda.urdf")
}

fn panda(tip: &str) -> RobotModel {
    RobotModel::from_urdf_file(&panda_path(), "panda_link0", tip).expect("panda.urdf loads")
}

fn fk(model: &RobotModel, q: &[f64]) -> Kinematics {
    let mut kin = Kinematics::new(model);
    kin.update(model, q);
    kin
}

fn random_q(model: &RobotModel, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let l = model.limits();
    (0..model.dof())
        .map(|i| {
            let (lo, hi) = (l.q_min[i].max(-PI), l.q_max[i].min(PI));
            rng.random_range(lo..=hi)
        })
        .collect()
}

fn assert_vec_close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64, what: &str) {
    assert!((a - b).norm() <= tol, "{what}: {a:?} vs {b:?}");
}

#[test]
fn panda_structure() {
    let m = panda("panda_link8");
    assert_eq!(m.dof(), 7);
    let names: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
    assert_eq!(m.joint_names(), names.as_slice());
    assert!(m.joint_kinds().iter().all(|k| *k == JointKind::Revolute));
    let mut links: Vec<String> = (0..=8).map(|i| format!("panda_link{i}")).collect();
    links.push("panda_hand".into());
    links.push("panda_tcp".into());
    assert_eq!(m.link_names(), links.as_slice());
    assert_eq!(m.base(), 0);
    assert_eq!(m.tip(), 8);
    assert_eq!(m.link_index("panda_tcp"), Some(10));
    assert_eq!(m.link_index("panda_leftfinger"), None);
    for l in 1..m.link_names().len() {
        assert!(m.link_parent(l).unwrap() < l);
    }
    assert_eq!(m.link_parent(0), None);
    let lim = m.limits();
    assert_eq!(
        lim.q_max,
        vec![2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
    );
    assert_eq!(
        lim.q_min,
        vec![
            -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973
        ]
    );
    assert_eq!(
        lim.qd_max,
        vec![2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
    );
    // A collision mesh per link 0..7 and the hand; one capsule, the fingers'.
    let hand = m.link_index("panda_hand").unwrap();
    let meshed: Vec<&str> = m
        .collision_meshes()
        .iter()
        .map(|r| m.link_names()[r.link].as_str())
        .collect();
    let mut want: Vec<String> = (0..8).map(|i| format!("panda_link{i}")).collect();
    want.push("panda_hand".into());
    assert_eq!(meshed, want);
    assert_eq!(m.capsules().len(), 1);
    assert_eq!(m.capsules()[0].link, hand);

    // Same chain up to the TCP.
    let t = panda("panda_tcp");
    assert_eq!(t.dof(), 7);
    assert_eq!(t.link_names(), links.as_slice());
    assert_eq!(t.tip(), 10);
}

#[test]
fn panda_check_values() {
    let m = panda("panda_link8");
    let kin = fk(&m, &[0.0; 7]);
    let f = kin.frame(m.tip());
    assert_vec_close(
        &f.translation.vector,
        &Vector3::new(0.088, 0.0, 0.926),
        1e-4,
        "flange at q=0",
    );
    let r = f.rotation.to_rotation_matrix().into_inner();
    let expect = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
    assert!((r - expect).abs().max() <= 1e-9, "R at q=0: {r}");

    // TCP: 0.1034 along the hand z = flange z = -world z.
    let tcp = kin.frame(m.link_index("panda_tcp").unwrap());
    assert_vec_close(
        &tcp.translation.vector,
        &Vector3::new(0.088, 0.0, 0.926 - 0.1034),
        1e-9,
        "tcp at q=0",
    );
    // Hand x axis is the flange x rotated by -pi/4 about the flange z.
    let hand = kin.frame(m.link_index("panda_hand").unwrap());
    let hx = hand.rotation * Vector3::x();
    let (c, s) = (FRAC_PI_4.cos(), FRAC_PI_4.sin());
    assert_vec_close(&hx, &Vector3::new(c, s, 0.0), 1e-9, "hand x at q=0");

    let q = [
        0.0,
        -FRAC_PI_4,
        0.0,
        -3.0 * FRAC_PI_4,
        0.0,
        FRAC_PI_2,
        FRAC_PI_4,
    ];
    let kin = fk(&m, &q);
    assert_vec_close(
        &kin.frame(m.tip()).translation.vector,
        &Vector3::new(0.3069, 0.0, 0.5903),
        1e-4,
        "flange at ready pose",
    );
}

#[test]
fn panda_capsules_world() {
    // The capsule model of the Panda (the shipped one has meshes).
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/urdf/panda_capsules.urdf");
    let m = RobotModel::from_urdf_file(&path, "panda_link0", "panda_link8").unwrap();
    let mut out = vec![(Point3::origin(), Point3::origin(), 0.0); m.capsules().len()];
    let kin = fk(&m, &[0.0; 7]);
    kin.world_capsules(&m, &mut out);
    let l1 = m.link_index("panda_link1").unwrap();
    let i = m.capsules().iter().position(|c| c.link == l1).unwrap();
    let (a, b, r) = out[i];
    // link1 capsule spans world z 0..0.283 at q = 0.
    let (lo, hi) = if a.z < b.z { (a, b) } else { (b, a) };
    assert_vec_close(&lo.coords, &Vector3::zeros(), 1e-9, "link1 capsule a");
    assert_vec_close(
        &hi.coords,
        &Vector3::new(0.0, 0.0, 0.283),
        1e-9,
        "link1 capsule b",
    );
    assert_eq!(r, 0.06);
    // link0 capsule lies along x.
    let (a, b, _) = out[m.capsules().iter().position(|c| c.link == 0).unwrap()];
    assert!(((a - b).x.abs() - 0.03).abs() < 1e-9 && (a - b).yz().norm() < 1e-9);

    // Rigid motion preserves segment lengths; the untouched tail of `out` stays as it was.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let q = random_q(&m, &mut rng);
    let kin = fk(&m, &q);
    let mut out2 =
        vec![(Point3::origin(), Point3::new(9.0, 9.0, 9.0), -1.0); m.capsules().len() + 1];
    kin.world_capsules(&m, &mut out2);
    for (cap, (a, b, r)) in m.capsules().iter().zip(&out2) {
        assert!(((a - b).norm() - (cap.a - cap.b).norm()).abs() < 1e-12);
        assert_eq!(*r, cap.radius);
        let f = kin.frame(cap.link);
        assert_vec_close(&(f * Point3::from(cap.a)).coords, &a.coords, 1e-12, "a");
    }
    assert_eq!(out2.last().unwrap().2, -1.0);
}

/// Central-difference position Jacobian of a point fixed in `link` (given in link coordinates).
fn fd_point_jacobian(
    m: &RobotModel,
    q: &[f64],
    link: usize,
    local: &Point3<f64>,
) -> Vec<Vector3<f64>> {
    let h = 1e-6;
    (0..m.dof())
        .map(|c| {
            let mut qp = q.to_vec();
            let mut qm = q.to_vec();
            qp[c] += h;
            qm[c] -= h;
            let pp = fk(m, &qp).frame(link) * local;
            let pm = fk(m, &qm).frame(link) * local;
            (pp - pm) / (2.0 * h)
        })
        .collect()
}

#[test]
fn point_jacobian_matches_finite_differences() {
    let m = panda("panda_link8");
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let cases = [
        ("panda_tcp", Point3::origin()),
        ("panda_link5", Point3::new(0.0, 0.08, -0.13)),
        ("panda_link3", Point3::new(0.03, -0.02, -0.1)),
        ("panda_link8", Point3::new(0.01, 0.02, 0.03)),
        ("panda_link1", Point3::new(0.05, 0.0, -0.2)),
        ("panda_link0", Point3::new(0.1, 0.1, 0.1)),
    ];
    let n = m.dof();
    let mut jac = vec![f64::NAN; 3 * n];
    let mut jac_t = vec![f64::NAN; 3 * n];
    for _ in 0..20 {
        let q = random_q(&m, &mut rng);
        let kin = fk(&m, &q);
        for (name, local) in &cases {
            let link = m.link_index(name).unwrap();
            let p = (kin.frame(link) * local).coords;
            kin.point_jacobian(&m, link, &p, &mut jac, n, 1);
            kin.point_jacobian(&m, link, &p, &mut jac_t, 1, 3);
            let fd = fd_point_jacobian(&m, &q, link, local);
            for c in 0..n {
                for r in 0..3 {
                    let e = (jac[r * n + c] - fd[c][r]).abs();
                    assert!(
                        e <= 1e-6,
                        "{name} J[{r},{c}] = {} vs fd {}",
                        jac[r * n + c],
                        fd[c][r]
                    );
                    assert_eq!(jac[r * n + c], jac_t[r + 3 * c], "layout");
                }
            }
        }
    }
    // Columns of joints after link3 are exactly zero.
    let kin = fk(&m, &[0.1; 7]);
    let l3 = m.link_index("panda_link3").unwrap();
    kin.point_jacobian(&m, l3, &Vector3::new(0.3, 0.2, 0.1), &mut jac, n, 1);
    for r in 0..3 {
        assert!(jac[r * n + 3..(r + 1) * n].iter().all(|v| *v == 0.0));
        assert!(jac[r * n..r * n + 3].iter().any(|v| *v != 0.0));
    }
}

#[test]
fn link_jacobian6_matches_finite_differences() {
    let m = panda("panda_tcp");
    let n = m.dof();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut jac = vec![f64::NAN; 6 * n];
    let h = 1e-6;
    for _ in 0..20 {
        let q = random_q(&m, &mut rng);
        let kin = fk(&m, &q);
        for name in ["panda_tcp", "panda_link5", "panda_link2", "panda_hand"] {
            let link = m.link_index(name).unwrap();
            // Column-major 6 × n.
            kin.link_jacobian6(&m, link, &mut jac, 1, 6);
            for c in 0..n {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[c] += h;
                qm[c] -= h;
                let (kp, km) = (fk(&m, &qp), fk(&m, &qm));
                let (fp, fm) = (kp.frame(link), km.frame(link));
                let v = (fp.translation.vector - fm.translation.vector) / (2.0 * h);
                // R(q+h) R(q-h)^T ≈ exp(2h [ω]×): the spatial angular velocity.
                let w: Vector3<f64> =
                    (fp.rotation * fm.rotation.inverse()).scaled_axis() / (2.0 * h);
                for r in 0..3 {
                    assert!(
                        (jac[c * 6 + r] - v[r]).abs() <= 1e-6,
                        "{name} lin [{r},{c}]"
                    );
                    assert!(
                        (jac[c * 6 + 3 + r] - w[r]).abs() <= 1e-6,
                        "{name} ang [{r},{c}]"
                    );
                }
            }
        }
    }
}

#[test]
fn tree_with_fingers_and_prismatic_tip() {
    // The file contains the two finger joints; with tip = link8 they are not in the model.
    let m = panda("panda_link8");
    assert_eq!(m.dof(), 7);
    assert!(m.link_names().iter().all(|n| !n.contains("finger")));
    // Down to a finger: 7 revolute + 1 prismatic.
    let f = panda("panda_leftfinger");
    assert_eq!(f.dof(), 8);
    assert_eq!(f.joint_kinds()[7], JointKind::Prismatic);
    assert_eq!(f.joint_names()[7], "panda_finger_joint1");
    assert_eq!(f.limits().q_max[7], 0.04);
    assert_eq!(f.link_names()[f.tip()], "panda_leftfinger");
    // The TCP still hangs off the hand through fixed joints.
    assert!(f.link_index("panda_tcp").is_some());
    let mut q = vec![0.0; 8];
    q[7] = 0.03;
    let kin = fk(&f, &q);
    let hand = kin.frame(f.link_index("panda_hand").unwrap());
    let finger = kin.frame(f.tip());
    let local = hand.inverse() * finger;
    assert_vec_close(
        &local.translation.vector,
        &Vector3::new(0.0, 0.03, 0.0584),
        1e-12,
        "finger in hand frame",
    );
}

const PRISMATIC: &str = r#"<robot name="slider">
  <link name="base"/>
  <link name="arm"/>
  <link name="slide"/>
  <link name="tool"/>
  <link name="sensor"/>
  <link name="wheel"/>
  <joint name="yaw" type="revolute">
    <parent link="base"/><child link="arm"/>
    <axis xyz="0 0 2"/>
    <limit lower="-3" upper="3" effort="1" velocity="1.5"/>
  </joint>
  <joint name="ext" type="prismatic">
    <origin xyz="0 0 1"/>
    <parent link="arm"/><child link="slide"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.8" effort="1" velocity="0.25"/>
  </joint>
  <joint name="mount" type="fixed">
    <origin xyz="0.5 0 0"/>
    <parent link="slide"/><child link="tool"/>
  </joint>
  <joint name="sensor_mount" type="fixed">
    <origin xyz="0 0.2 0" rpy="0.3 0.2 0.1"/>
    <parent link="arm"/><child link="sensor"/>
  </joint>
  <joint name="spin" type="continuous">
    <parent link="tool"/><child link="wheel"/>
    <axis xyz="0 1 0"/>
  </joint>
</robot>"#;

#[test]
fn prismatic_chain_inline() {
    let m = RobotModel::from_urdf_str(PRISMATIC, "base", "tool").unwrap();
    assert_eq!(m.dof(), 2);
    assert_eq!(
        m.joint_kinds(),
        &[JointKind::Revolute, JointKind::Prismatic]
    );
    assert_eq!(m.link_names(), &["base", "arm", "slide", "tool", "sensor"]);
    assert_eq!(m.tip(), 3);
    assert_eq!(m.limits().qd_max, vec![1.5, 0.25]);
    let (th, s) = (0.7, 0.3);
    let kin = fk(&m, &[th, s]);
    let p = kin.frame(m.tip()).translation.vector;
    let reach = s + 0.5;
    assert_vec_close(
        &p,
        &Vector3::new(reach * th.cos(), reach * th.sin(), 1.0),
        1e-12,
        "tool",
    );
    let mut j = [f64::NAN; 6];
    kin.point_jacobian(&m, m.tip(), &p, &mut j, 2, 1);
    let expect = [
        -reach * th.sin(),
        th.cos(),
        reach * th.cos(),
        th.sin(),
        0.0,
        0.0,
    ];
    for (a, b) in j.iter().zip(expect) {
        assert!((a - b).abs() < 1e-12, "{j:?} vs {expect:?}");
    }
    let mut j6 = [f64::NAN; 12];
    kin.link_jacobian6(&m, m.tip(), &mut j6, 2, 1);
    assert_eq!(&j6[6..], &[0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);

    // Sensor: fixed to `arm`, moved by `yaw` only; URDF rpy is R = Rz(y) Ry(p) Rx(r).
    let sensor = m.link_index("sensor").unwrap();
    let kin0 = fk(&m, &[0.0, s]);
    let r = kin0.frame(sensor).rotation;
    let expect = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.2)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3);
    assert!(r.angle_to(&expect) < 1e-12);
    kin.point_jacobian(&m, sensor, &Vector3::new(1.0, 1.0, 1.0), &mut j, 2, 1);
    assert_eq!([j[1], j[3], j[5]], [0.0, 0.0, 0.0]);
}

#[test]
fn continuous_joint_limits() {
    let m = RobotModel::from_urdf_str(PRISMATIC, "slide", "wheel").unwrap();
    assert_eq!(m.dof(), 1);
    assert_eq!(m.joint_kinds(), &[JointKind::Continuous]);
    assert_eq!(m.link_names(), &["slide", "tool", "wheel"]);
    let l = m.limits();
    assert_eq!(
        (l.q_min[0], l.q_max[0], l.qd_max[0]),
        (f64::NEG_INFINITY, f64::INFINITY, f64::INFINITY)
    );
    // A point 1 m along the wheel x, spinning about y: y × x = -z.
    let kin = fk(&m, &[0.0]);
    let p = kin.frame(2) * Point3::new(1.0, 0.0, 0.0);
    let mut j = [f64::NAN; 3];
    kin.point_jacobian(&m, 2, &p.coords, &mut j, 1, 1);
    assert_eq!(j, [0.0, 0.0, -1.0]);
}

const SHAPES: &str = r#"<robot name="shapes">
  <link name="a">
    <collision><geometry><box size="1 1 1"/></geometry></collision>
    <collision><origin xyz="1 2 3"/><geometry><sphere radius="0.1"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.2" length="0.4"/></geometry></collision>
    <collision><geometry><mesh filename="x.stl"/></geometry></collision>
  </link>
</robot>"#;

#[test]
fn capsules_from_shapes() {
    let m = RobotModel::from_urdf_str(SHAPES, "a", "a").unwrap();
    assert_eq!(m.dof(), 0);
    let c = m.capsules();
    assert_eq!(c.len(), 2);
    assert_eq!(c[0].a, Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(c[0].b, c[0].a);
    assert_eq!(c[0].radius, 0.1);
    // Along the collision z, which rpy turns onto -y/+y.
    assert_vec_close(&c[1].a, &Vector3::new(0.0, 0.2, 0.0), 1e-12, "cyl a");
    assert_vec_close(&c[1].b, &Vector3::new(0.0, -0.2, 0.0), 1e-12, "cyl b");
}

#[test]
fn errors_name_the_problem() {
    let e = RobotModel::from_urdf_file(&panda_path(), "panda_link0", "gripper").unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, RobotError::UnknownLink { role: "tip", .. }),
        "{msg}"
    );
    assert!(
        msg.contains("'gripper'") && msg.contains("panda_link3") && msg.contains("panda_tcp"),
        "{msg}"
    );
    assert!(msg.contains("panda.urdf"), "{msg}");

    let e = RobotModel::from_urdf_file(&panda_path(), "world", "panda_link8").unwrap_err();
    assert!(matches!(e, RobotError::UnknownLink { role: "base", .. }));
    assert!(e.to_string().contains("'world'") && e.to_string().contains("panda_link0"));

    let e = RobotModel::from_urdf_file(&panda_path(), "panda_link5", "panda_link2").unwrap_err();
    assert!(matches!(e, RobotError::NoChain { .. }), "{e}");
    assert!(e.to_string().contains("panda_link5") && e.to_string().contains("panda_link2"));

    let e = RobotModel::from_urdf_file(Path::new("/nonexistent/r.urdf"), "a", "b").unwrap_err();
    assert!(matches!(e, RobotError::Io { .. }) && e.to_string().contains("/nonexistent/r.urdf"));

    let e = RobotModel::from_urdf_str("<robot><link name=", "a", "b").unwrap_err();
    assert!(matches!(e, RobotError::Parse { .. }), "{e}");

    let no_limit = PRISMATIC.replace(
        r#"<limit lower="0" upper="0.8" effort="1" velocity="0.25"/>"#,
        "",
    );
    let e = RobotModel::from_urdf_str(&no_limit, "base", "tool").unwrap_err();
    assert!(
        matches!(e, RobotError::BadJoint { ref joint, .. } if joint == "ext"),
        "{e}"
    );

    let zero_axis = PRISMATIC.replace(r#"<axis xyz="1 0 0"/>"#, r#"<axis xyz="0 0 0"/>"#);
    let e = RobotModel::from_urdf_str(&zero_axis, "base", "tool").unwrap_err();
    assert!(
        matches!(e, RobotError::BadJoint { ref joint, .. } if joint == "ext"),
        "{e}"
    );

    let two_parents = PRISMATIC.replace(
        r#"<parent link="slide"/><child link="tool"/>"#,
        r#"<parent link="slide"/><child link="arm"/>"#,
    );
    let e = RobotModel::from_urdf_str(&two_parents, "base", "tool").unwrap_err();
    assert!(
        matches!(e, RobotError::NotTree { ref link, .. } if link == "arm"),
        "{e}"
    );

    let undeclared = PRISMATIC.replace(r#"<child link="wheel"/>"#, r#"<child link="wheeel"/>"#);
    let e = RobotModel::from_urdf_str(&undeclared, "base", "tool").unwrap_err();
    assert!(e.to_string().contains("wheeel"), "{e}");
}

/// RUSTSEC-2026-0194/0195 (quick-xml 0.39 under urdf-rs): XML shaped to
/// exhaust the parser is refused by a linear pre-scan, with line and column,
/// before quick-xml sees it; the shipped robots pass it.
#[test]
fn xml_shaped_to_exhaust_the_parser_is_refused_first() {
    let attrs: String = (0..20_000).map(|i| format!(" a{i}=\"1\"")).collect();
    let wide = format!("<robot name=\"r\">\n  <link name=\"l\"{attrs}/>\n</robot>");
    let e = RobotModel::from_urdf_str(&wide, "l", "l")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("2:3") && e.contains("more than 64 attributes"),
        "{e}"
    );

    let ns: String = (0..100)
        .map(|i| format!(" xmlns:n{i}=\"urn:{i}\""))
        .collect();
    let spaced = format!("<robot name=\"r\"{ns}><link name=\"l\"/></robot>");
    let e = RobotModel::from_urdf_str(&spaced, "l", "l")
        .unwrap_err()
        .to_string();
    assert!(e.contains("namespace declarations"), "{e}");

    // Quoted '=' and '>' are values, not attributes or tag ends.
    let quoted = format!(
        "<robot name=\"a=b>c\"><link name=\"l\"{}/></robot>",
        (0..60)
            .map(|i| format!(" a{i}='x=y>z'"))
            .collect::<String>()
    );
    let e = RobotModel::from_urdf_str(&quoted, "l", "l")
        .err()
        .map(|e| e.to_string());
    assert!(!e.as_deref().unwrap_or("").contains("attributes"), "{e:?}");

    let huge = "x".repeat(URDF_MAX_BYTES + 1);
    let e = RobotModel::from_urdf_str(&huge, "l", "l")
        .unwrap_err()
        .to_string();
    assert!(e.contains("more than the"), "{e}");

    for urdf in ["panda.urdf", "ur5.urdf"] {
        let p = panda_path().with_file_name(urdf);
        let xml = std::fs::read_to_string(&p).unwrap();
        guard_xml(&xml, urdf).unwrap_or_else(|e| panic!("{urdf}: {e}"));
    }
}

#[test]
fn comments_cdata_and_processing_instructions_are_not_attributes_and_hostile_xml_still_is_refused()
{
    let chain = r#"<link name="a"/><link name="b"/>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#;
    let banner = format!("<!-- {} -->", "a=\"b\" ".repeat(200));
    let friendly = format!(
        "\u{feff}<?xml version=\"1.0\"?>\r\n{banner}\r\n<!DOCTYPE robot SYSTEM \"urdf.dtd\">\r\n\
         <robot name=\"r\" xmlns:xacro=\"http://ros.org/wiki/xacro\">\r\n<?tool x=y?>\r\n\
         <gazebo><![CDATA[<joint a=b c=d {}>]]></gazebo>\r\n{chain}\r\n</robot>",
        "e=f ".repeat(100)
    );
    let m = RobotModel::from_urdf_str(&friendly, "a", "b").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.joint_names(), ["j"]);

    let entities = format!(
        "<?xml version=\"1.0\"?>\n<!DOCTYPE robot [<!ENTITY lol \"lol\">]>\n<robot name=\"r\">{chain}</robot>"
    );
    let e = RobotModel::from_urdf_str(&entities, "a", "b")
        .unwrap_err()
        .to_string();
    assert!(e.contains("2:1") && e.contains("entities"), "{e}");

    let deep = format!(
        "<robot name=\"r\">{chain}<gazebo>{}{}</gazebo></robot>",
        "<x>".repeat(100),
        "</x>".repeat(100)
    );
    let e = RobotModel::from_urdf_str(&deep, "a", "b")
        .unwrap_err()
        .to_string();
    assert!(e.contains("nested more than 64 deep"), "{e}");

    let broken = format!("<robot name=\"r\">\n{chain}\n<link name=\"c\"></joint>\n</robot>");
    let e = RobotModel::from_urdf_str(&broken, "a", "b")
        .unwrap_err()
        .to_string();
    assert!(e.contains("5:") && e.contains("not well-formed XML"), "{e}");
}
