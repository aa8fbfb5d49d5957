//! Unit tests of the loader on in-memory texts. The fixture files are exercised
//! by `tests/config_fixtures.rs`.

use super::*;

/// A directory with the files the stack texts below reference.
fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/stacks")
}

fn stack_path() -> PathBuf {
    fixture_dir().join("inline.toml")
}

const HEAD: &str = r#"[robot]
urdf = "dummy/robot.urdf"
base = "link0"
tip = "tcp"

[inputs.skin]
transport = "sim"
topic = "panda/skin"
kind = "tactile"
calibration = "dummy/skin.toml"

[output]
transport = "sim"
topic = "panda/command"
"#;

fn load(tail: &str) -> Result<Stack, ConfigError> {
    Stack::from_str(&format!("{HEAD}{tail}"), &stack_path())
}

fn invalid(tail: &str) -> (Location, String, String) {
    match load(tail) {
        Err(ConfigError::Invalid {
            loc,
            context,
            message,
        }) => (loc, context, message),
        other => panic!("expected Invalid, got {other:?}"),
    }
}

/// 1-based line of `needle`'s first occurrence in the full text, and its column.
fn position_of(tail: &str, needle: &str) -> (usize, usize) {
    let text = format!("{HEAD}{tail}");
    let off = text.find(needle).expect("needle in text");
    line_col(&text, off)
}

#[test]
fn line_col_counts_from_one_and_in_characters() {
    let t = "ab\ncdé\nxyz";
    assert_eq!(line_col(t, 0), (1, 1));
    assert_eq!(line_col(t, 1), (1, 2));
    assert_eq!(line_col(t, 2), (1, 3)); // the newline itself
    assert_eq!(line_col(t, 3), (2, 1));
    // 'é' is 2 bytes (5..7): the 'x' after "cdé\n" is at byte 8.
    assert_eq!(line_col(t, 8), (3, 1));
    assert_eq!(line_col(t, 9), (3, 2));
    // Inside 'é' (byte 6) maps to 'é' itself, column 3.
    assert_eq!(line_col(t, 6), (2, 3));
    assert_eq!(line_col(t, 100), (3, 4));
}

#[test]
fn minimal_stack_gets_defaults() {
    let s = load("[[task]]\nname = \"contact\"\nplugin = \"contact\"\nuses = [\"skin\"]\n")
        .expect("valid");
    assert_eq!(s.tasks.len(), 1);
    let t = &s.tasks[0];
    assert_eq!(t.plugin, PluginRef::Name("contact".into()));
    assert_eq!(t.on_error, OnError::Stop);
    assert!(t.params.is_empty());
    assert_eq!(s.robot.rate_hz, DEFAULT_RATE_HZ);
    assert_eq!(s.robot.urdf, fixture_dir().join("dummy/robot.urdf"));
    assert_eq!(
        s.inputs["skin"].calibration.as_deref(),
        Some(fixture_dir().join("dummy/skin.toml").as_path())
    );
    assert_eq!(s.inputs["skin"].max_age_ms, DEFAULT_MAX_AGE_MS);
    assert_eq!(s.inputs["skin"].on_stale, OnStale::Stop);
    assert_eq!(
        s.perception["skin"],
        PerceptionSection::Tactile(TactilePerception {
            threshold: DEFAULT_TACTILE_THRESHOLD,
            min_taxels: DEFAULT_MIN_TAXELS
        })
    );
    assert_eq!(s.composer, ComposerSection::default());
    assert_eq!(s.limits, LimitsSection::default());
    assert!(!s.monitor.enabled);
    assert_eq!(s.dir, fixture_dir());
    // The header `[[task]]` is on the line after HEAD.
    let head_lines = HEAD.lines().count();
    assert_eq!(s.task_line_col(0), (head_lines + 1, 1));
}

#[test]
fn integers_are_accepted_for_floats() {
    let s = load("[[task]]\nname = \"a\"\nplugin = \"a\"\n[composer]\ndamping = 1\n").unwrap();
    assert_eq!(s.composer.damping, 1.0);
}

#[test]
fn bad_value_location_is_exact() {
    // Hand-placed: the value `0.0` of `damping`, on its own line, after 4 spaces of
    // indentation and `damping = ` (10 characters): column 15.
    let tail = "[[task]]\nname = \"a\"\nplugin = \"a\"\n\n[composer]\n    damping = 0.0\n";
    let (loc, context, message) = invalid(tail);
    let head_lines = HEAD.lines().count();
    assert_eq!((loc.line, loc.column), (head_lines + 6, 15));
    assert_eq!(context, "[composer]");
    assert!(message.contains("damping"), "{message}");
    let shown = format!(
        "{}",
        ConfigError::Invalid {
            loc: loc.clone(),
            context,
            message
        }
    );
    assert!(
        shown.starts_with(&format!(
            "{}:{}:15: [composer]: ",
            stack_path().display(),
            head_lines + 6
        )),
        "{shown}"
    );
}

#[test]
fn undeclared_input_points_at_the_name_in_uses() {
    let tail = "[[task]]\nname = \"avoid\"\nplugin = \"obstacle\"\nuses = [\"skin\", \"lidar\"]\n";
    let (loc, context, message) = invalid(tail);
    assert_eq!((loc.line, loc.column), position_of(tail, "\"lidar\""));
    assert_eq!(context, "task `avoid`");
    assert_eq!(message, "uses undeclared input `lidar` (declared: skin)");
}

#[test]
fn nan_deep_in_params_is_refused_with_its_path() {
    let tail = "[[task]]\nname = \"contact\"\nplugin = \"contact\"\nparams = { gain = 1.0, activation = { on = 400, full = nan } }\n";
    let (loc, context, message) = invalid(tail);
    assert_eq!((loc.line, loc.column), position_of(tail, "nan"));
    assert_eq!(context, "task `contact`");
    assert!(
        message.contains("`params.activation.full` is `nan`"),
        "{message}"
    );
}

#[test]
fn inf_in_params_array_is_refused() {
    let tail = "[[task]]\nname = \"t\"\nplugin = \"t\"\n[task.params]\nw = [1.0, -inf]\n";
    let (loc, _, message) = invalid(tail);
    assert_eq!((loc.line, loc.column), position_of(tail, "-inf"));
    assert!(message.contains("`params.w[1]`"), "{message}");
}

#[test]
fn serde_errors_name_the_task() {
    // The unknown key is in the second task; the message must say which.
    let tail = "[[task]]\nname = \"a\"\nplugin = \"a\"\n[[task]]\nname = \"b\"\nplugin = \"b\"\ngian = 2\n";
    let (loc, context, message) = invalid(tail);
    assert_eq!(context, "task `b`");
    assert_eq!((loc.line, loc.column), position_of(tail, "gian"));
    assert!(message.contains("unknown field `gian`"), "{message}");
}

#[test]
fn serde_errors_name_the_input() {
    let tail = "[inputs.tof]\ntransport = \"carrier-pigeon\"\ntopic = \"t\"\nkind = \"tof\"\n[[task]]\nname = \"a\"\nplugin = \"a\"\n";
    let (loc, context, message) = invalid(tail);
    assert_eq!(context, "input `tof`");
    assert_eq!(
        (loc.line, loc.column),
        position_of(tail, "\"carrier-pigeon\"")
    );
    assert!(message.contains("unknown variant"), "{message}");
}

#[test]
fn params_are_kept_verbatim_for_both_spellings() {
    let inline = load(
        "[[task]]\nname = \"a\"\nplugin = \"a\"\nparams = { gain = 2.0, act = { on = 1, full = 2 } }\n",
    )
    .unwrap();
    let section = load(
        "[[task]]\nname = \"a\"\nplugin = \"a\"\n[task.params]\ngain = 2.0\nact = { on = 1, full = 2 }\n",
    )
    .unwrap();
    assert_eq!(inline.tasks[0].params, section.tasks[0].params);
    assert_eq!(
        inline.tasks[0].params["act"]["full"],
        toml::Value::Integer(2)
    );
}

#[test]
fn task_order_is_priority_order() {
    let s = load(
        "[[task]]\nname = \"first\"\nplugin = \"x\"\n[[task]]\nname = \"second\"\nplugin = \"x\"\non_error = \"drop_task\"\n",
    )
    .unwrap();
    let names: Vec<_> = s.tasks.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["first", "second"]);
    assert_eq!(s.tasks[1].index, 1);
    assert_eq!(s.tasks[1].on_error, OnError::DropTask);
    assert!(s.task_line_col(1).0 > s.task_line_col(0).0);
}

#[test]
fn perception_key_of_the_other_kind_is_refused() {
    let tail = "[perception.skin]\neps = 0.1\n[[task]]\nname = \"a\"\nplugin = \"a\"\n";
    let (loc, context, message) = invalid(tail);
    assert_eq!(context, "perception `skin`");
    assert_eq!((loc.line, loc.column), position_of(tail, "0.1"));
    assert!(message.contains("tof setting"), "{message}");
}

#[test]
fn velocity_scale_above_one_is_refused() {
    let (_, context, message) =
        invalid("[[task]]\nname = \"a\"\nplugin = \"a\"\n[limits]\nvelocity_scale = 1.5\n");
    assert_eq!(context, "[limits]");
    assert!(message.contains("(0, 1]"), "{message}");
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let p = fixture_dir().join("no-such-stack.toml");
    let e = Stack::load(&p).unwrap_err();
    assert!(matches!(e, ConfigError::Io { .. }));
    assert!(e.to_string().contains("no-such-stack.toml"), "{e}");
}

#[test]
fn a_task_without_name_is_called_by_its_position() {
    let tail = "[[task]]\nname = \"a\"\nplugin = \"a\"\n[[task]]\nplugin = \"b\"\n";
    let (loc, context, message) = invalid(tail);
    assert_eq!(context, "task #2");
    assert_eq!(message, "missing field `name`");
    // serde reports a missing key at the table that lacks it: the second header.
    let second = tail.rfind("[[task]]").unwrap();
    assert_eq!(
        (loc.line, loc.column),
        line_col(&format!("{HEAD}{tail}"), HEAD.len() + second)
    );
}

#[test]
fn interleaved_sections_name_the_innermost() {
    // `[composer]` sits between a task and that task's `[task.params]`; an error in
    // `[composer]` must not be blamed on the task.
    let tail = "[[task]]\nname = \"a\"\nplugin = \"a\"\n[composer]\ndamping = \"x\"\n[task.params]\ngain = 1\n";
    let (_, context, message) = invalid(tail);
    assert_eq!(context, "[composer]");
    assert!(message.contains("invalid type"), "{message}");
}

#[test]
fn an_error_after_a_non_ascii_comment_points_where_an_editor_shows_it() {
    let tail = "# Ünïcödé — ✓ “quoted” comment\n[[task]]\nname = \"a\"\nplugin = \"a\"\n[limits]\nvelocity_scale = 1.5\n";
    let (loc, _, message) = invalid(tail);
    let text = format!("{HEAD}{tail}");
    let line = text
        .lines()
        .position(|l| l.starts_with("velocity_scale"))
        .unwrap()
        + 1;
    assert_eq!((loc.line, loc.column), (line, 18), "{message}");
}
