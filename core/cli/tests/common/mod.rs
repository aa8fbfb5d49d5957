//! What the CLI's integration tests share: the repository root and the
//! folders holding this build's plugin libraries.
// Each test binary uses its own subset.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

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
