//! Shared helpers of the engine's integration tests.
#![allow(dead_code)]

use priostack_engine::config::Stack;
use priostack_engine::cycle::Runtime;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .expect("repo root")
}

/// A fresh temporary directory for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("priostack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create temp dir");
    dir
}

/// Compile `examples/c_posture/posture.c` with the system C compiler into
/// `dir/lib{name}.so`, with extra `-D` definitions.
pub fn build_c_posture(dir: &Path, name: &str, defines: &[&str]) -> PathBuf {
    let src = repo().join("examples/c_posture/posture.c");
    let include = repo().join("core/abi/include");
    let out = dir.join(format!("lib{name}.so"));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let mut cmd = Command::new(&cc);
    cmd.args([
        "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
    ])
    .arg("-I")
    .arg(&include);
    for d in defines {
        cmd.arg(format!("-D{d}"));
    }
    cmd.arg("-o").arg(&out).arg(&src).arg("-lm");
    let status = cmd.status().unwrap_or_else(|e| panic!("running {cc}: {e}"));
    assert!(status.success(), "{cc} failed to build {}", src.display());
    out
}

/// The directory holding the workspace's plugin cdylibs for this test binary.
pub fn plugin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let deps = exe.parent().expect("deps dir");
    for dir in [
        deps.to_path_buf(),
        deps.parent().expect("profile dir").to_path_buf(),
    ] {
        if dir
            .join(format!(
                "{}contact{}",
                std::env::consts::DLL_PREFIX,
                std::env::consts::DLL_SUFFIX
            ))
            .is_file()
        {
            return dir;
        }
    }
    panic!("plugin cdylibs not built next to {}", exe.display());
}

/// Path of a workspace plugin library by name.
pub fn plugin(name: &str) -> PathBuf {
    plugin_dir().join(format!(
        "{}{name}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ))
}

/// The Panda's ready pose (rad).
pub const READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

/// A Panda stack (1 kHz, command on a `sim` output) with `body` (inputs and
/// tasks) after its header; plugins from this build and from `dir`.
pub fn stack_text(dir: &Path, body: &str) -> String {
    format!(
        "plugin_path = [{:?}, {:?}]\n[robot]\nurdf = {:?}\nbase = \"panda_link0\"\ntip = \"panda_tcp\"\nrate_hz = 1000.0\n\n[output]\ntransport = \"sim\"\ntopic = \"panda/command\"\n\n{body}",
        plugin_dir().display().to_string(),
        dir.display().to_string(),
        repo()
            .join("configs/robots/panda.urdf")
            .display()
            .to_string(),
    )
}

/// Load [`stack_text`] (written to `dir/stack.toml`) into a runtime.
pub fn stack(dir: &Path, body: &str) -> Runtime {
    load(&dir.join("stack.toml"), &stack_text(dir, body))
}

/// Write `text` to `path` and load it into a runtime.
pub fn load(path: &Path, text: &str) -> Runtime {
    std::fs::write(path, text).unwrap();
    Runtime::new(Stack::load(path).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"))
}
