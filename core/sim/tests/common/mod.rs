//! Shared helpers of the simulator's integration tests.
#![allow(dead_code)]

use priostack_engine::config::Stack;
use priostack_engine::cycle::Runtime;
use priostack_engine::perception::CalibrationFile;
use std::path::{Path, PathBuf};

/// A path in the repository.
pub fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

/// The directory with the workspace's plugin cdylibs for this test binary.
pub fn plugin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let deps = exe.parent().expect("deps").to_path_buf();
    let lib = format!(
        "{}contact{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    [deps.clone(), deps.parent().expect("profile").to_path_buf()]
        .into_iter()
        .find(|d| d.join(&lib).is_file())
        .unwrap_or_else(|| panic!("plugin cdylibs not built next to {}", exe.display()))
}

/// Load a stack file of the repository (plugins from this build).
pub fn runtime(rel: &str) -> Runtime {
    let path = repo(rel);
    let mut stack = Stack::load(&path).unwrap_or_else(|e| panic!("{e}"));
    stack.plugin_path.insert(0, plugin_dir());
    Runtime::new(stack).unwrap_or_else(|e| panic!("{e}"))
}

/// Write `body` (robot section and output added) as a stack in `dir` and load it.
pub fn runtime_from(dir: &Path, body: &str) -> Runtime {
    let text = format!(
        "plugin_path = [{:?}]\n[robot]\nurdf = {:?}\nbase = \"panda_link0\"\ntip = \"panda_tcp\"\n\n[output]\ntransport = \"sim\"\ntopic = \"cmd\"\n\n{body}",
        plugin_dir().display().to_string(),
        repo("configs/robots/panda.urdf").display().to_string()
    );
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).unwrap();
    Runtime::new(Stack::load(&path).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"))
}

/// A fresh temporary directory.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("priostack-sim-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The shipped Panda set-up: model (base → TCP), skin and ToF calibrations, and
/// the pick-and-place scene.
pub fn shipped() -> (
    priostack_engine::robot::RobotModel,
    priostack_engine::perception::SkinCalibration,
    priostack_engine::perception::TofCalibration,
    priostack_sim::Scene,
) {
    use priostack_engine::perception::{SkinCalibration, TofCalibration};
    let model = priostack_engine::robot::RobotModel::from_urdf_file(
        &repo("configs/robots/panda.urdf"),
        "panda_link0",
        "panda_tcp",
    )
    .unwrap();
    let link = |n: &str| model.link_index(n);
    let skin = SkinCalibration::load(&repo("configs/skins/panda.toml"), &link).unwrap();
    let tof = TofCalibration::load(&repo("configs/sensors/tof_ring.toml"), &link).unwrap();
    let scene = priostack_sim::Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    (model, skin, tof, scene)
}

/// Points the plugin search at this build's cdylibs (once per test binary):
/// stacks loaded through `experiment` then find the plugins just built.
pub fn set_plugin_path_once() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    // SAFETY: set once, before any other thread of this test binary reads the
    // environment through the plugin search (Once serialises it).
    ONCE.call_once(|| unsafe { std::env::set_var("PRIOSTACK_PLUGIN_PATH", plugin_dir()) });
}
