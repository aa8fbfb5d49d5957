//! Loads every stack fixture in `tests/fixtures/stacks`: `valid-*.toml` must load,
//! `invalid-*.toml` must be refused with a message that contains the file name,
//! a `line:column` and the text of the fixture's first line `# expect: TEXT`.

use std::path::{Path, PathBuf};

use priostack_engine::config::{ConfigError, PluginRef, Projector, Stack};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/stacks")
}

fn stacks(prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(fixtures())
        .expect("fixture folder")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with(prefix) && name.ends_with(".toml")
        })
        .collect();
    v.sort();
    v
}

/// `path:LINE:COLUMN: ` with LINE, COLUMN ≥ 1, at the start of the message.
fn has_location_prefix(message: &str, path: &Path) -> bool {
    let Some(rest) = message.strip_prefix(&format!("{}:", path.display())) else {
        return false;
    };
    let mut parts = rest.splitn(3, ':');
    let is_pos = |s: Option<&str>| {
        s.and_then(|s| s.parse::<usize>().ok())
            .is_some_and(|n| n >= 1)
    };
    is_pos(parts.next()) && is_pos(parts.next())
}

#[test]
fn valid_fixtures_load() {
    let valid = stacks("valid-");
    assert!(
        valid.len() >= 4,
        "expected at least 4 valid fixtures, found {valid:?}"
    );
    for path in valid {
        if let Err(e) = Stack::load(&path) {
            panic!("{} should load, got: {e}", path.display());
        }
    }
}

#[test]
fn invalid_fixtures_fail_where_they_say() {
    let invalid = stacks("invalid-");
    assert!(
        invalid.len() >= 14,
        "expected the invalid fixtures, found {invalid:?}"
    );
    for path in invalid {
        let text = std::fs::read_to_string(&path).expect("fixture readable");
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{}: first line must be `# expect: ...`", path.display()));
        let err = match Stack::load(&path) {
            Ok(_) => panic!("{} should be refused (expected `{expect}`)", path.display()),
            Err(e) => e,
        };
        assert!(
            matches!(
                err,
                ConfigError::Syntax { .. } | ConfigError::Invalid { .. }
            ),
            "{}: {err:?}",
            path.display()
        );
        let message = err.to_string();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        assert!(
            message.contains(name),
            "{}: `{message}` lacks the file name",
            path.display()
        );
        assert!(
            has_location_prefix(&message, &path),
            "{}: `{message}` does not start with file:line:column",
            path.display()
        );
        assert!(
            message.contains(expect),
            "{}: `{message}` does not contain `{expect}`",
            path.display()
        );
    }
}

#[test]
fn full_fixture_has_every_value() {
    let s = Stack::load(&fixtures().join("valid-full.toml")).expect("valid-full loads");
    let dir = fixtures();
    assert_eq!(s.plugin_path[0], dir.join("dummy"));
    assert_eq!(s.robot.rate_hz, 1000.0);
    assert_eq!(s.robot.qdd_max.as_deref().map(<[f64]>::len), Some(7));
    assert_eq!(s.robot.jerk_max.as_ref().map(|j| j[1]), Some(3750.0));
    assert_eq!(s.inputs.len(), 4);
    assert_eq!(s.inputs["tof"].max_age_ms, 150.0);
    assert_eq!(s.inputs["joints"].calibration, None);
    assert_eq!(
        s.perception.len(),
        2,
        "one perception entry per tactile/tof input"
    );
    let names: Vec<_> = s.tasks.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["contact", "trajectory", "avoid"]);
    assert_eq!(
        s.tasks[1].plugin,
        PluginRef::Path(dir.join("dummy/libdummy_task.so"))
    );
    assert_eq!(s.tasks[2].uses, ["tof", "raw"]);
    assert_eq!(s.tasks[0].params["gain"].as_float(), Some(5e-6));
    assert_eq!(s.composer.projector, Projector::Paper);
    assert_eq!(s.limits.velocity_scale, 0.5);
    assert!(s.monitor.enabled);
    assert_eq!(s.monitor.key_prefix, "priostack/panda");
    // The first `[[task]]` header of valid-full.toml is on line 53.
    let header = s
        .text
        .lines()
        .position(|l| l == "[[task]]")
        .expect("a task header")
        + 1;
    assert_eq!(s.task_line_col(0), (header, 1));
}

#[test]
fn isolation_defaults_come_from_plugins_and_tasks_override_them() {
    use priostack_engine::config::{DEFAULT_MEMORY_MB, Isolation};
    let s = Stack::load(&fixtures().join("valid-isolation.toml")).expect("valid-isolation loads");
    let [hold, own] = [&s.tasks[0].isolation, &s.tasks[1].isolation];
    assert_eq!(hold.isolation, Isolation::Process, "from [plugins]");
    assert_eq!(hold.memory_mb, 256.0, "from [plugins]");
    assert_eq!(hold.deadline_ms, 0.8, "the task's own");
    assert_eq!(hold.restart, 3);
    assert_eq!(own.isolation, Isolation::None, "the task's own");
    assert_eq!(own.deadline_ms, 20.0, "ten periods at 500 Hz");
    assert_eq!(own.restart, 0);
    let minimal = Stack::load(&fixtures().join("valid-minimal.toml")).expect("loads");
    let m = &minimal.tasks[0].isolation;
    assert_eq!(
        (m.isolation, m.memory_mb, m.restart),
        (Isolation::None, DEFAULT_MEMORY_MB, 0)
    );
}
