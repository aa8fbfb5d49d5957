//! Collision meshes from URDFs: where `package://`, `file://` and relative
//! filenames are found, what each format gives, and what a missing, broken or
//! hostile mesh file does (an error naming the URDF, link, `<collision>`,
//! URI and cause; never a panic).

use nalgebra::Point3;
use parry3d_f64::query::PointQuery;
use priostack_robot::{Body, MeshSearch, RobotError, RobotModel};
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn shipped_meshes() -> PathBuf {
    repo().join("configs/robots/franka_description/meshes/collision")
}

/// configs/robots/panda.urdf, base to TCP.
fn shipped_panda() -> RobotModel {
    RobotModel::from_urdf_file(
        &repo().join("configs/robots/panda.urdf"),
        "panda_link0",
        "panda_tcp",
    )
    .unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("priostack-meshes-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A one-link robot whose link has one `<collision>` with `geometry`.
fn one_link(geometry: &str) -> String {
    format!(
        r#"<robot name="r">
  <link name="base"/>
  <link name="arm">
    <collision><origin xyz="0 0 0.1"/><geometry>{geometry}</geometry></collision>
  </link>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/>
  </joint>
</robot>"#
    )
}

/// `urdf` written as `dir/robot.urdf` and loaded (base → arm).
fn model_in(dir: &Path, urdf: &str) -> RobotModel {
    let path = dir.join("robot.urdf");
    std::fs::write(&path, urdf).unwrap();
    RobotModel::from_urdf_file(&path, "base", "arm").unwrap_or_else(|e| panic!("{e}"))
}

fn body_error(model: &RobotModel, search: &MeshSearch) -> String {
    match model.body(search) {
        Ok(b) => panic!("expected an error, got {} hulls", b.hulls.len()),
        Err(e @ RobotError::BadGeometry { .. }) => e.to_string(),
        Err(e) => panic!("wrong error kind: {e}"),
    }
}

fn cube_obj(half: f64) -> String {
    let mut s = String::from("# cube\no cube\n");
    for k in 0..8 {
        let c = |bit: usize| if k & bit == 0 { -half } else { half };
        s += &format!("v {} {} {}\n", c(1), c(2), c(4));
    }
    for f in [
        [1, 3, 4, 2],
        [5, 6, 8, 7],
        [1, 2, 6, 5],
        [3, 7, 8, 4],
        [1, 5, 7, 3],
        [2, 4, 8, 6],
    ] {
        s += &format!("f {} {} {} {}\n", f[0], f[1], f[2], f[3]);
    }
    s
}

/// A COLLADA cube of half size `half` in centimetres (`<unit meter="0.01">`).
fn cube_dae(half_cm: f64) -> String {
    let mut v = String::new();
    for k in 0..8 {
        let c = |bit: usize| if k & bit == 0 { -half_cm } else { half_cm };
        v += &format!("{} {} {} ", c(1), c(2), c(4));
    }
    let tris = "0 2 3 0 3 1 4 5 7 4 7 6 0 1 5 0 5 4 2 6 7 2 7 3 0 4 6 0 6 2 1 3 7 1 7 5";
    format!(
        r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="centimeter" meter="0.01"/><up_axis>Z_UP</up_axis></asset>
  <library_geometries>
    <geometry id="cube-mesh" name="cube">
      <mesh>
        <source id="cube-positions">
          <float_array id="cube-positions-array" count="24">{v}</float_array>
          <technique_common>
            <accessor source="#cube-positions-array" count="8" stride="3">
              <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
            </accessor>
          </technique_common>
        </source>
        <vertices id="cube-vertices"><input semantic="POSITION" source="#cube-positions"/></vertices>
        <triangles count="12"><input semantic="VERTEX" source="#cube-vertices" offset="0"/><p>{tris}</p></triangles>
      </mesh>
    </geometry>
  </library_geometries>
  <library_visual_scenes>
    <visual_scene id="Scene" name="Scene">
      <node id="cube" name="cube"><instance_geometry url="#cube-mesh"/></node>
    </visual_scene>
  </library_visual_scenes>
  <scene><instance_visual_scene url="#Scene"/></scene>
</COLLADA>"##
    )
}

/// The single hull of `body` behaves as an axis-aligned cube of `half` at z = 0.1.
fn assert_cube(body: &Body, half: f64) {
    assert_eq!(body.hulls.len(), 1);
    let h = &body.hulls[0];
    assert_eq!(h.faces(), 6);
    let outside = Point3::new(half + 0.05, 0.0, 0.1);
    let d = h.shape().distance_to_local_point(&outside, true);
    assert!((d - 0.05).abs() < 1e-6, "distance {d}");
    assert!(h.within_local(&Point3::new(0.0, 0.0, 0.1 + half - 1e-3), 0.0));
}

#[test]
fn a_strangers_panda_urdf_finds_its_meshes_through_the_package_path_and_matches_ours() {
    // The corpus's public Panda names package://example-robot-data/robots/
    // panda_description/meshes/collision/*.stl: lay the same files out under
    // a root the way that package installs them.
    let root = temp_dir("erd");
    let dir = root.join("example-robot-data/robots/panda_description/meshes/collision");
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(shipped_meshes()).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    let public = RobotModel::from_urdf_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/urdf_corpus/public/panda.urdf"),
        "panda_link0",
        "panda_hand_tcp",
    )
    .unwrap();
    // Without the root: an error naming the link, the URI and where it looked.
    let err = body_error(&public, &MeshSearch::default());
    assert!(
        err.contains("panda_link0") && err.contains("collision #0"),
        "{err}"
    );
    assert!(err.contains("package `example-robot-data`"), "{err}");
    assert!(err.contains("package_path"), "{err}");

    let theirs = public.body(&MeshSearch::new(vec![root.clone()])).unwrap();
    let ours_model = shipped_panda();
    let ours = ours_model.body(&MeshSearch::default()).unwrap();
    // Every link of ours with a mesh has the same hull in theirs.
    assert_eq!(ours.hulls.len(), 9, "link0..link7 and the hand");
    for h in &ours.hulls {
        let name = &ours_model.link_names()[h.link];
        let l = public.link_index(name).unwrap();
        let other = theirs
            .hulls
            .iter()
            .find(|o| o.link == l)
            .unwrap_or_else(|| panic!("{name}: no hull in the public URDF"));
        assert_eq!(h.shape().points(), other.shape().points(), "{name}");
    }
}

#[test]
fn package_uris_resolve_in_every_documented_layout() {
    let root = temp_dir("layouts");
    let mesh = |dir: &Path| {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join("cube.obj"), cube_obj(0.02)).unwrap();
    };
    // ROOT/NAME/REST, ROOT/share/NAME/REST and ROOT = NAME.
    mesh(&root.join("a/pkg_a/meshes"));
    mesh(&root.join("b/share/pkg_b/meshes"));
    mesh(&root.join("pkg_c/meshes"));
    // A URDF inside its own package finds the package through its ancestors.
    mesh(&root.join("ws/pkg_d/meshes"));
    let urdf_dir = root.join("ws/pkg_d/urdf");
    std::fs::create_dir_all(&urdf_dir).unwrap();
    let search = MeshSearch::new(vec![root.join("a"), root.join("b"), root.join("pkg_c")]);
    for (uri, want) in [
        (
            "package://pkg_a/meshes/cube.obj",
            root.join("a/pkg_a/meshes/cube.obj"),
        ),
        (
            "package://pkg_b/meshes/cube.obj",
            root.join("b/share/pkg_b/meshes/cube.obj"),
        ),
        (
            "package://pkg_c/meshes/cube.obj",
            root.join("pkg_c/meshes/cube.obj"),
        ),
        (
            "package://pkg_d/meshes/cube.obj",
            root.join("ws/pkg_d/meshes/cube.obj"),
        ),
        ("../meshes/cube.obj", urdf_dir.join("../meshes/cube.obj")),
    ] {
        assert_eq!(
            search.resolve(uri, Some(&urdf_dir)).as_ref(),
            Ok(&want),
            "{uri}"
        );
    }
    let abs = root.join("a/pkg_a/meshes/cube.obj");
    let file_uri = format!("file://{}", abs.display());
    assert_eq!(search.resolve(&file_uri, None), Ok(abs));
    for (uri, says) in [
        ("https://example.com/cube.stl", "not fetched"),
        ("package://pkg_a", "no file inside package"),
        ("package:///meshes/cube.obj", "no package"),
        (
            "package://nowhere/cube.obj",
            "package `nowhere` has no file",
        ),
        ("meshes/cube.obj", "given as text"),
    ] {
        let urdf_dir = if uri.starts_with("meshes") {
            None
        } else {
            Some(urdf_dir.as_path())
        };
        let e = search.resolve(uri, urdf_dir).unwrap_err();
        assert!(e.contains(says), "{uri}: {e}");
    }
}

#[test]
fn stl_obj_and_collada_become_the_same_cube() {
    let dir = temp_dir("formats");
    std::fs::write(dir.join("cube.obj"), cube_obj(0.03)).unwrap();
    std::fs::write(dir.join("cube.dae"), cube_dae(3.0)).unwrap();
    assert_cube(
        &model_in(&dir, &one_link(r#"<mesh filename="cube.obj"/>"#))
            .body(&MeshSearch::default())
            .unwrap(),
        0.03,
    );
    assert_cube(
        &model_in(&dir, &one_link(r#"<mesh filename="cube.dae"/>"#))
            .body(&MeshSearch::default())
            .unwrap(),
        0.03,
    );
    // scale applies per axis before the origin: a 2 cm cube scaled ×1.5.
    std::fs::write(dir.join("small.obj"), cube_obj(0.02)).unwrap();
    assert_cube(
        &model_in(
            &dir,
            &one_link(r#"<mesh filename="small.obj" scale="1.5 1.5 1.5"/>"#),
        )
        .body(&MeshSearch::default())
        .unwrap(),
        0.03,
    );
    // A box is a convex piece too, without any file.
    let m = model_in(&dir, &one_link(r#"<box size="0.06 0.06 0.06"/>"#));
    assert!(m.collision_meshes().is_empty());
    assert_cube(&m.body(&MeshSearch::default()).unwrap(), 0.03);
}

#[test]
fn a_missing_mesh_is_an_error_only_where_the_mesh_is_needed() {
    let dir = temp_dir("missing");
    let m = model_in(
        &dir,
        &one_link(r#"<mesh filename="package://not_installed/meshes/arm.stl"/>"#),
    );
    // Kinematics need no mesh.
    assert_eq!(m.dof(), 1);
    assert_eq!(m.collision_meshes().len(), 1);
    let err = body_error(&m, &MeshSearch::default());
    assert!(
        err.contains("robot.urdf") && err.contains("link 'arm' collision #0"),
        "{err}"
    );
    assert!(
        err.contains("package://not_installed/meshes/arm.stl"),
        "{err}"
    );
}

#[test]
fn broken_and_hostile_mesh_files_are_clear_errors() {
    let dir = temp_dir("hostile");
    let stl = std::fs::read(shipped_meshes().join("link1.stl")).unwrap();
    let mut nan_ascii = String::from("solid x\n");
    for v in [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, f64::NAN, 0.0]] {
        nan_ascii += &format!(
            "facet normal 0 0 1\nouter loop\nvertex {} {} {}\nvertex 0 0 1\nvertex 1 1 1\nendloop\nendfacet\n",
            v[0], v[1], v[2]
        );
    }
    nan_ascii += "endsolid x\n";
    let flat = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n";
    let cases: Vec<(&str, Vec<u8>, &[&str])> = vec![
        ("empty.stl", Vec::new(), &["not a readable mesh"]),
        (
            "truncated.stl",
            stl[..stl.len() / 2].to_vec(),
            &["not a readable mesh"],
        ),
        (
            "garbage.stl",
            (0..5000u32).map(|k| (k * 7919 % 251) as u8).collect(),
            &["not a readable mesh"],
        ),
        (
            "nan.stl",
            nan_ascii.into_bytes(),
            &["not finite", "not a readable mesh"],
        ),
        ("flat.obj", flat.as_bytes().to_vec(), &["flat"]),
        (
            "points.obj",
            b"v 0 0 0\nv 1 0 0\n".to_vec(),
            &["at least 4", "not a readable mesh"],
        ),
        (
            "cube.ply",
            b"ply\nformat ascii 1.0\n".to_vec(),
            &["not a readable mesh"],
        ),
    ];
    for (name, bytes, says) in cases {
        std::fs::write(dir.join(name), bytes).unwrap();
        let m = model_in(&dir, &one_link(&format!(r#"<mesh filename="{name}"/>"#)));
        let err = body_error(&m, &MeshSearch::default());
        assert!(err.contains("link 'arm' collision #0"), "{name}: {err}");
        assert!(err.contains(name), "{name}: {err}");
        assert!(says.iter().any(|s| err.contains(s)), "{name}: {err}");
    }
    // Larger than a mesh may be: refused before reading (a sparse file).
    let big = std::fs::File::create(dir.join("big.stl")).unwrap();
    big.set_len(priostack_robot::MESH_MAX_BYTES + 1).unwrap();
    let m = model_in(&dir, &one_link(r#"<mesh filename="big.stl"/>"#));
    let err = body_error(&m, &MeshSearch::default());
    assert!(err.contains("more than the"), "{err}");
    // A scale of zero flattens any mesh: refused with the URDF.
    let path = dir.join("zero.urdf");
    std::fs::write(
        &path,
        one_link(r#"<mesh filename="flat.obj" scale="1 0 1"/>"#),
    )
    .unwrap();
    let e = RobotModel::from_urdf_file(&path, "base", "arm").unwrap_err();
    assert!(e.to_string().contains("scale"), "{e}");
    // So does a box without volume or of NaN size.
    for size in ["0 0.1 0.1", "0.1 NaN 0.1", "-1 1 1"] {
        std::fs::write(&path, one_link(&format!(r#"<box size="{size}"/>"#))).unwrap();
        let e = RobotModel::from_urdf_file(&path, "base", "arm").unwrap_err();
        assert!(
            e.to_string().contains("link 'arm' collision #0: box size"),
            "{size}: {e}"
        );
    }
}

#[test]
fn the_shipped_panda_hulls_are_the_meshes() {
    // Franka's collision meshes are convex: every vertex of each STL lies on
    // its hull (within the STL's f32 precision).
    let model = shipped_panda();
    let body = model.body(&MeshSearch::default()).unwrap();
    for (m, h) in model.collision_meshes().iter().zip(&body.hulls) {
        let file = MeshSearch::default()
            .resolve(&m.uri, model.urdf_dir())
            .unwrap();
        let vertices = priostack_robot::mesh_vertices(&file).unwrap();
        for v in vertices {
            let d = h
                .shape()
                .distance_to_local_point(&Point3::from(v.coords), false);
            assert!(d < 1.5e-3, "{}: a vertex {d} m inside the hull", m.uri);
        }
    }
    // The finger capsule remains.
    assert_eq!(body.capsules.len(), 1);
    assert!((body.capsules[0].a.z - 0.1).abs() < 1e-12);
}
