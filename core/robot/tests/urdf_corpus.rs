//! URDF files from the wild: every chain of `tests/urdf_corpus/manifest.toml`
//! (files written in the shapes ROS description packages have, a public
//! Panda, and a UR5 and a Kinova shipped by the `example-robot-data` PyPI
//! package) loads with the joints the manifest lists, and its frames and
//! point Jacobians agree with pinocchio's to 1e-9
//! (`tests/urdf/pinocchio_frames.py`, in a venv of its own made by
//! `scripts/python-env.sh`).

use priostack_robot::{Kinematics, RobotModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Deserialize)]
struct Manifest {
    chain: Vec<Chain>,
}

#[derive(Deserialize)]
struct Chain {
    file: Option<String>,
    site_packages: Option<String>,
    base: String,
    tip: String,
    dof: usize,
    joints: Vec<String>,
}

const TOLERANCE: f64 = 1e-9;
const CASES: usize = 8;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn corpus() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/urdf_corpus")
}

fn manifest() -> Manifest {
    let text = std::fs::read_to_string(corpus().join("manifest.toml")).unwrap();
    toml::from_str(&text).unwrap_or_else(|e| panic!("manifest.toml: {e}"))
}

fn python() -> PathBuf {
    let out = Command::new("bash")
        .arg(repo().join("scripts/python-env.sh"))
        .arg(repo().join("tests/urdf/requirements.txt"))
        .output()
        .expect("run scripts/python-env.sh");
    assert!(
        out.status.success(),
        "scripts/python-env.sh tests/urdf/requirements.txt: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

fn script() -> PathBuf {
    repo().join("tests/urdf/pinocchio_frames.py")
}

/// The file of `c`: in the corpus, or inside the venv's site-packages.
fn urdf_of(c: &Chain, python: Option<&Path>) -> Option<PathBuf> {
    if let Some(f) = &c.file {
        return Some(corpus().join(f));
    }
    let rel = c.site_packages.as_ref().expect("file or site_packages");
    let out = Command::new(python?)
        .arg(script())
        .arg("--resolve")
        .arg(rel)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{rel} not in the venv's site-packages"
    );
    Some(PathBuf::from(String::from_utf8(out.stdout).unwrap().trim()))
}

#[test]
fn every_corpus_chain_loads_with_the_joints_of_the_manifest() {
    let m = manifest();
    assert!(m.chain.len() >= 10, "a corpus of at least ten chains");
    for c in m.chain.iter().filter(|c| c.file.is_some()) {
        let path = urdf_of(c, None).unwrap();
        let model = RobotModel::from_urdf_file(&path, &c.base, &c.tip)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(model.dof(), c.dof, "{}", path.display());
        assert_eq!(
            model.joint_names(),
            c.joints.as_slice(),
            "{}",
            path.display()
        );
    }
}

#[test]
fn every_corpus_chain_agrees_with_pinocchio() {
    let python = python();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut worst = 0.0f64;
    for c in manifest().chain {
        let path = urdf_of(&c, Some(&python)).unwrap();
        let model = RobotModel::from_urdf_file(&path, &c.base, &c.tip)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let n = model.dof();
        let links = model.link_names().to_vec();
        let mut kin = Kinematics::new(&model);
        let mut cases = Vec::new();
        let mut ours = Vec::new();
        for _ in 0..CASES {
            let q: Vec<f64> = (0..n).map(|_| rng.random_range(-1.5..1.5)).collect();
            let link = rng.random_range(0..links.len());
            let local = nalgebra::Vector3::from_fn(|_, _| rng.random_range(-0.2..0.2));
            kin.update(&model, &q);
            let point = kin.frame(link) * nalgebra::Point3::from(local);
            let mut jac = vec![0.0; 3 * n];
            kin.point_jacobian(&model, link, &point.coords, &mut jac, n, 1);
            cases.push(json!({"q": q, "link": links[link], "point": [local.x, local.y, local.z]}));
            ours.push((kin.frames().to_vec(), jac));
        }
        let request = json!({
            "urdf": path, "base": c.base, "tip": c.tip,
            "joints": model.joint_names(), "links": links, "cases": cases,
        });
        let file = std::env::temp_dir().join(format!(
            "priostack-urdf-{}-{}-{}.json",
            std::process::id(),
            c.base,
            c.tip
        ));
        std::fs::write(&file, request.to_string()).unwrap();
        let out = Command::new(&python)
            .arg(script())
            .arg(&file)
            .output()
            .unwrap();
        let _ = std::fs::remove_file(&file);
        assert!(
            out.status.success(),
            "pinocchio on {}: {}{}",
            path.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let theirs: Value = serde_json::from_slice(&out.stdout).unwrap();
        for (k, (frames, jac)) in ours.iter().enumerate() {
            let t = &theirs["cases"][k];
            let mut err = 0.0f64;
            for (name, iso) in links.iter().zip(frames) {
                let f = &t["frames"][name];
                let r = iso.rotation.to_rotation_matrix();
                for i in 0..3 {
                    err = err.max((iso.translation.vector[i] - num(&f["position"][i])).abs());
                    for j in 0..3 {
                        err = err.max((r[(i, j)] - num(&f["rotation"][i][j])).abs());
                    }
                }
            }
            for r in 0..3 {
                for j in 0..n {
                    err = err.max((jac[r * n + j] - num(&t["jacobian"][r][j])).abs());
                }
            }
            assert!(
                err <= TOLERANCE,
                "{} ({} → {}), case {k}: {err:e} from pinocchio",
                path.display(),
                c.base,
                c.tip
            );
            worst = worst.max(err);
        }
    }
    println!("largest difference from pinocchio: {worst:e}");
}

fn num(v: &Value) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("pinocchio gave {v} where a number was expected"))
}
