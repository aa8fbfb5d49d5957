//! Test helpers shared by the crates that run the hostile plugins
//! (core/sim/tests/contained.rs, core/cli/tests/contained.rs and
//! core/cli/tests/e2e.rs include this file by path): build one, and put it
//! into the paper's stack.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// Compile `tests/hostile/hostile.c` with `-DHOSTILE_<FAULT>` into
/// `dir/libhostile_<fault>.so`; `repo` is the repository root.
pub fn build(repo: &Path, dir: &Path, fault: &str) -> PathBuf {
    let name = fault.to_lowercase();
    let out = dir.join(format!("libhostile_{name}.so"));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let status = Command::new(&cc)
        .args([
            "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
        ])
        .arg("-I")
        .arg(repo.join("core/abi/include"))
        .arg(format!("-DHOSTILE_{}", fault.to_uppercase()))
        .arg("-o")
        .arg(&out)
        .arg(repo.join("tests/hostile/hostile.c"))
        .status()
        .unwrap_or_else(|e| panic!("running {cc}: {e}"));
    assert!(
        status.success(),
        "{cc} failed on hostile.c -DHOSTILE_{fault}"
    );
    out
}

/// A `[[task]]` named `stranger` running `plugin`, misbehaving after
/// `after` updates, with `on_error` and any `extra` keys.
pub fn task(plugin: &Path, on_error: &str, after: u32, extra: &str) -> String {
    format!(
        "[[task]]\nname = \"stranger\"\nplugin = {:?}\non_error = {on_error:?}\n{extra}params = {{ after = {after} }}\n",
        plugin.display().to_string()
    )
}

/// The text of the paper's stack (configs/stacks/proxy_tact.toml of
/// `repo`) with absolute paths, `task` added as its last task and
/// `plugins` as its `[plugins]` section, its plugins searched in
/// `plugin_dir` first.
pub fn paper_stack(repo: &Path, plugin_dir: &Path, plugins: &str, task: &str) -> String {
    let configs = repo.join("configs").canonicalize().expect("configs folder");
    let text = std::fs::read_to_string(repo.join("configs/stacks/proxy_tact.toml"))
        .expect("the paper's stack")
        .replace("\"../", &format!("\"{}/", configs.display()))
        .replace("[composer]", &format!("{task}\n[composer]"));
    format!(
        "plugin_path = [{:?}]\n{text}\n[plugins]\n{plugins}\n",
        plugin_dir.display().to_string()
    )
}
