//! Plugins written in C and C++ (examples/c_posture, examples/cpp_height),
//! compiled here with the system compilers: each passes the conformance
//! checks and runs in the example stack, holding the TCP height while the C
//! posture task centres the joints in the null space.

use priostack_engine::config::Stack;
use priostack_engine::cycle::{Runtime, Status};
use priostack_engine::robot::Kinematics;
use priostack_testkit::Conformance;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("priostack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Compile `src` into `dir/lib{name}.so` with `compiler` (`$CC`/`$CXX` or the default).
fn compile(dir: &Path, compiler: (&str, &str), std: &str, src: &str, name: &str) -> PathBuf {
    let cc = std::env::var(compiler.0).unwrap_or_else(|_| compiler.1.into());
    let out = dir.join(format!("lib{name}.so"));
    let status = Command::new(&cc)
        .args([
            std, "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC", "-I",
        ])
        .arg(repo().join("core/abi/include"))
        .arg("-o")
        .arg(&out)
        .arg(repo().join(src))
        .arg("-lm")
        .status()
        .unwrap_or_else(|e| panic!("running {cc}: {e}"));
    assert!(status.success(), "{cc} failed on {src}");
    out
}

fn build_both(dir: &Path) -> (PathBuf, PathBuf) {
    (
        compile(
            dir,
            ("CC", "cc"),
            "-std=c11",
            "examples/c_posture/posture.c",
            "posture_c",
        ),
        compile(
            dir,
            ("CXX", "c++"),
            "-std=c++17",
            "examples/cpp_height/height.cpp",
            "height_cpp",
        ),
    )
}

#[test]
fn c_and_cpp_plugins_pass_the_conformance_checks() {
    let dir = temp_dir("foreign-conf");
    let (c, cpp) = build_both(&dir);
    let r = Conformance::new(&c).params("gain = 1.0").assert();
    assert_eq!((r.name.as_str(), r.max_rows), ("posture_c", 7));
    assert!(
        r.alloc_counted_updates > 0,
        "C allocations are counted: {r:?}"
    );
    let r = Conformance::new(&cpp)
        .params("gain = 2.0\nheight = 0.45")
        .assert();
    assert_eq!((r.name.as_str(), r.max_rows), ("height_cpp", 1));
    // The refusing Jacobian service makes the C++ task return an error, not crash.
    assert!(r.hostile.1 >= 1, "{r:?}");
    // Bad params come back as a create error with the plugin's message.
    let err = Conformance::new(&cpp)
        .params("gain = 2.0")
        .run()
        .unwrap_err();
    assert!(err.to_string().contains("`height`"), "{err}");
}

#[test]
fn cpp_height_and_c_posture_run_in_the_example_stack() {
    let dir = temp_dir("foreign-stack");
    build_both(&dir);
    let text = std::fs::read_to_string(repo().join("examples/cpp_height/stack.toml")).unwrap();
    let text = format!(
        "plugin_path = [{:?}]\n{}",
        dir.display().to_string(),
        text.replace(
            "\"../../configs/robots/panda.urdf\"",
            &format!(
                "{:?}",
                repo()
                    .join("configs/robots/panda.urdf")
                    .display()
                    .to_string()
            )
        )
    );
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).unwrap();
    let mut rt = Runtime::new(Stack::load(&path).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    let plugins: Vec<(String, String)> = rt
        .task_plugins()
        .map(|(p, v)| (p.to_owned(), v.to_owned()))
        .collect();
    assert_eq!(plugins[0].0, "height_cpp");
    assert_eq!(plugins[1].0, "posture_c");
    let model = rt.model().clone();
    let mut kin = Kinematics::new(&model);
    let tip_z = |kin: &mut Kinematics, q: &[f64]| {
        kin.update(&model, q);
        kin.frame(model.tip()).translation.vector.z
    };
    let mut q = vec![0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let z0 = tip_z(&mut kin, &q);
    let dt = rt.dt();
    for k in 0..4000 {
        rt.step(k as f64 * dt, &q, &[]).unwrap();
        let cmd = rt.command();
        assert!(cmd.iter().all(|v| v.is_finite()));
        for (qi, v) in q.iter_mut().zip(cmd) {
            *qi += v * dt;
        }
    }
    assert_eq!(rt.status(), Status::Running);
    let z = tip_z(&mut kin, &q);
    assert!(
        (z - 0.45).abs() < 0.005,
        "TCP height {z0:.4} → {z:.4}, target 0.45"
    );
    let height = rt.task_report(0).unwrap();
    assert!(
        height.ran && height.rows == 1 && height.residual < 0.005,
        "{height:?}"
    );
}
