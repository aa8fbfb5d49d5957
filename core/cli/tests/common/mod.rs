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

/// A copy of a shipped stack with its topics and monitoring prefix moved under
/// `prefix` (so parallel runs do not meet), every transport set to
/// `transport`, and paths made absolute.
pub fn stack_variant(dir: &Path, shipped: &str, prefix: &str, transport: &str) -> PathBuf {
    let configs = repo().join("configs");
    let text = std::fs::read_to_string(configs.join("stacks").join(shipped))
        .unwrap()
        .replace("topic = \"panda/", &format!("topic = \"{prefix}/panda/"))
        .replace(
            "key_prefix = \"priostack/panda\"",
            &format!("key_prefix = \"{prefix}\""),
        )
        .replace(
            "transport = \"iceoryx2\"",
            &format!("transport = \"{transport}\""),
        )
        .replace("\"../", &format!("\"{}/", configs.display()))
        // Margin for the shared 2-core CI VMs, which stall now and then for
        // 100-300 ms (hypervisor steal: every process freezes, the clocks do
        // not), which the shipped 50-250 ms age limits rightly turn into a
        // safe stop. These tests are about the transports carrying a run, so
        // every input here tolerates a 1 s stall; staleness itself is tested
        // by injection in sim time (docs/SAFETY.md, row 8).
        .replace("max_age_ms = 50.0 ", "max_age_ms = 1000.0 ")
        .replace("max_age_ms = 200.0 ", "max_age_ms = 1000.0 ")
        .replace("max_age_ms = 250.0 ", "max_age_ms = 1000.0 ")
        // A short reach from start 1 and back (about 10 s) instead of the
        // 195 s pick-and-place: the same tasks, sensors and transports.
        .replace(
            "scenes/pick_place.toml#waypoint",
            "scenes/short_reach.toml#waypoint",
        );
    let path = dir.join(shipped);
    std::fs::write(&path, text).unwrap();
    path
}
