//! What the CLI's integration tests share: the repository root and the
//! folders holding this build's plugin libraries.
// Each test binary uses its own subset.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// A `PRIOSTACK_PLUGIN_PATH` of `extra`, then this build's plugin folders: a
/// clean build keeps the cdylibs in `deps/`, not next to the binary.
pub fn plugin_dirs_with(extra: &[&Path]) -> String {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    let mut dirs: Vec<PathBuf> = extra.iter().map(|p| p.to_path_buf()).collect();
    dirs.push(deps.to_path_buf());
    dirs.push(deps.parent().unwrap().to_path_buf());
    std::env::join_paths(dirs).unwrap().into_string().unwrap()
}

/// This build's plugin folders as a `PRIOSTACK_PLUGIN_PATH`.
pub fn plugin_dirs() -> String {
    plugin_dirs_with(&[])
}

/// `priostack` of this build, run in the repository with this build's plugins.
pub fn priostack_command() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_priostack"));
    c.current_dir(repo())
        .env("PRIOSTACK_PLUGIN_PATH", plugin_dirs());
    c
}

/// Run `priostack ARGS` to completion.
pub fn priostack(args: &[&str]) -> Output {
    priostack_command()
        .args(args)
        .output()
        .expect("run priostack")
}

/// stdout and stderr of `o`, in that order.
pub fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// `--listen` for a `priostack run` whose stack monitors over zenoh: any
/// free loopback port, so that tests running at the same time do not fight
/// over the shipped configuration's 7447.
pub const LOOPBACK_ANY_PORT: &str = "tcp/127.0.0.1:0";

/// The examples' Python (a venv with eclipse-zenoh, iceoryx2 and mcap,
/// created once by `scripts/python-env.sh`).
pub fn python() -> PathBuf {
    let o = Command::new("bash")
        .arg(repo().join("scripts/python-env.sh"))
        .output()
        .expect("run scripts/python-env.sh");
    assert!(
        o.status.success(),
        "python-env.sh failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    PathBuf::from(String::from_utf8(o.stdout).unwrap().trim())
}
