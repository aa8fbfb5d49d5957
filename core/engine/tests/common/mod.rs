//! Shared helpers of the engine's integration tests.
#![allow(dead_code)]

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
