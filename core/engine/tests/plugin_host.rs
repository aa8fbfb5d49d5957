//! The plugin host against real libraries: the workspace's Rust plugins and the
//! C example compiled here with the system C compiler, including deliberately
//! broken builds that must be refused before any of their functions runs.

#![allow(clippy::needless_range_loop)] // joint-indexed checks read clearer with indices

mod common;

use common::{build_c_posture, plugin, temp_dir};
use priostack_abi::{PsContext, PsMatrixMut, PsSlice, PsSliceMut, PsTaskOutput};
use priostack_engine::host::{CreateArgs, Form, LoadError, Plugin, TaskInstance};
use priostack_engine::robot::RobotModel;
use std::path::Path;

/// The Panda of `configs/robots/panda.urdf`.
fn robot() -> RobotModel {
    RobotModel::from_urdf_file(
        &common::repo().join("configs/robots/panda.urdf"),
        "panda_link0",
        "panda_tcp",
    )
    .expect("the shipped Panda URDF")
}

fn create(
    plugin: std::sync::Arc<Plugin>,
    r: &RobotModel,
    text: &str,
    params: &toml::Value,
) -> Result<TaskInstance, String> {
    TaskInstance::create(
        plugin,
        &CreateArgs {
            robot: r,
            rate_hz: 1000.0,
            task_name: "t",
            stack_path: Path::new("stack.toml"),
            stack_text: text,
            task_index: 0,
            inputs: &[],
            params: Some(params),
        },
    )
    .map_err(|e| e.to_string())
}

struct Buffers {
    jac: Vec<f64>,
    reference: Vec<f64>,
    gradient: Vec<f64>,
    activation: Vec<f64>,
}

fn run_update(inst: &mut TaskInstance, q: &[f64]) -> (Result<(), String>, Buffers, u32) {
    let m = inst.max_rows();
    let mut b = Buffers {
        jac: vec![0.0; m * 7],
        reference: vec![0.0; m],
        gradient: vec![0.0; 7],
        activation: vec![0.0; m],
    };
    let qd = [0.0; 7];
    let ctx = PsContext {
        struct_size: std::mem::size_of::<PsContext>(),
        time: 0.0,
        dt: 0.001,
        cycle: 1,
        q: PsSlice {
            ptr: q.as_ptr(),
            len: q.len(),
        },
        qd: PsSlice {
            ptr: qd.as_ptr(),
            len: 7,
        },
        frames: std::ptr::null(),
        links: 0,
        jacobian: None,
        host: std::ptr::null(),
        contacts: std::ptr::null(),
        n_contacts: 0,
        obstacles: std::ptr::null(),
        n_obstacles: 0,
        inputs: std::ptr::null(),
        n_inputs: 0,
    };
    let mut out = PsTaskOutput {
        rows: 0,
        reserved: 0,
        jacobian: PsMatrixMut {
            ptr: b.jac.as_mut_ptr(),
            rows: m,
            cols: 7,
            row_stride: 7,
            col_stride: 1,
        },
        reference: PsSliceMut {
            ptr: b.reference.as_mut_ptr(),
            len: m,
        },
        gradient: PsSliceMut {
            ptr: b.gradient.as_mut_ptr(),
            len: 7,
        },
        activation: PsSliceMut {
            ptr: b.activation.as_mut_ptr(),
            len: m,
        },
        residual: 0.0,
        phase: 0,
        flags: 0,
    };
    let r = inst
        .update(&ctx, &mut out)
        .map_err(|e| format!("status {}: {}", e.status, e.message));
    (r, b, out.rows)
}

#[test]
fn workspace_plugins_load_with_names_and_versions() {
    for name in ["contact", "trajectory", "obstacle", "faulty"] {
        let p = Plugin::load(&plugin(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(p.name(), name);
        assert_eq!(p.version(), env!("CARGO_PKG_VERSION"));
        assert_eq!(p.abi_minor(), priostack_abi::ABI_MINOR);
    }
}

#[test]
fn c_plugin_runs_and_reads_params_through_the_host() {
    let dir = temp_dir("c-ok");
    let lib = build_c_posture(&dir, "posture_c", &[]);
    let p = Plugin::load(&lib).expect("C plugin loads");
    assert_eq!((p.name(), p.version()), ("posture_c", "0.1.0"));
    let r = robot();
    let params: toml::Value = toml::from_str("gain = 2.0\nweight = 0.5").unwrap();
    let mut inst = create(p, &r, "", &params).expect("create");
    assert_eq!((inst.max_rows(), inst.form()), (7, Form::Reference));
    let q = [0.5, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0];
    let (res, b, rows) = run_update(&mut inst, &q);
    res.unwrap();
    assert_eq!(rows, 7);
    for i in 0..7 {
        let mid = 0.5 * (r.limits().q_min[i] + r.limits().q_max[i]);
        assert!(
            (b.reference[i] + 2.0 * (q[i] - mid)).abs() < 1e-12,
            "row {i}"
        );
        assert_eq!(b.activation[i], 0.5);
        for c in 0..7 {
            assert_eq!(b.jac[i * 7 + c], if i == c { 1.0 } else { 0.0 });
        }
    }
    // Missing gain: the C plugin's own message comes back through the host.
    let p = Plugin::load(&lib).unwrap();
    let err = create(p, &r, "", &toml::Value::Table(Default::default()))
        .err()
        .expect("refused");
    assert!(
        err.contains("params need a number `gain`") && err.contains("posture_c"),
        "{err}"
    );
}

#[test]
fn abi_mismatches_are_refused_before_any_function_runs() {
    let dir = temp_dir("c-bad");
    let marker = dir.join("called.txt");
    let mark = format!("POSTURE_MARKER_FILE=\"{}\"", marker.display());
    let size = format!(
        "expected at least {} bytes, found 24",
        std::mem::size_of::<priostack_abi::PsPluginTable>()
    );
    let cases: [(&str, &str, &str); 3] = [
        (
            "major",
            "POSTURE_ABI_MAJOR=2",
            "ABI major version mismatch: expected 1, found 2",
        ),
        (
            "hash",
            "POSTURE_LAYOUT_HASH=0x1234ull",
            "layout hash mismatch: expected",
        ),
        ("size", "POSTURE_TABLE_SIZE=24", &size),
    ];
    for (name, define, expected) in cases {
        let lib = build_c_posture(&dir, &format!("bad_{name}"), &[define, &mark]);
        let err = Plugin::load(&lib).expect_err(name).to_string();
        assert!(err.contains(expected), "{name}: {err}");
        assert!(
            err.contains(&lib.display().to_string()),
            "{name}: names the library: {err}"
        );
    }
    assert!(!marker.exists(), "a refused plugin's create() ran");
    // Control: the good build does run create (so the marker mechanism works).
    let good = build_c_posture(&dir, "good", &[&mark]);
    let r = robot();
    let params: toml::Value = toml::from_str("gain = 1.0").unwrap();
    let _inst = create(Plugin::load(&good).unwrap(), &r, "", &params).unwrap();
    assert!(marker.exists(), "the marker mechanism works");
}

#[test]
fn libraries_that_are_not_plugins_are_refused() {
    let dir = temp_dir("not-plugin");
    let src = dir.join("empty.c");
    std::fs::write(&src, "int answer(void) { return 42; }\n").unwrap();
    let lib = dir.join("libempty.so");
    let ok = std::process::Command::new("cc")
        .args(["-shared", "-fPIC", "-o"])
        .arg(&lib)
        .arg(&src)
        .status()
        .unwrap();
    assert!(ok.success());
    assert!(matches!(
        Plugin::load(&lib),
        Err(LoadError::NotAPlugin { .. })
    ));
    let text = dir.join("libtext.so");
    std::fs::write(&text, "not an ELF file").unwrap();
    let err = Plugin::load(&text).expect_err("text file");
    assert!(matches!(err, LoadError::Open { .. }), "{err}");
    assert!(err.to_string().contains("libtext.so"), "{err}");
}

#[test]
fn panics_are_contained_and_poison_the_instance() {
    let p = Plugin::load(&plugin("faulty")).unwrap();
    let r = robot();
    let text = "[[task]]\nname = \"t\"\nparams = { fault = \"panic\", after = 1 }\n";
    let mut inst = create(p, &r, text, &toml::Value::Table(Default::default())).unwrap();
    let q = [0.0; 7];
    run_update(&mut inst, &q).0.expect("first cycle is healthy");
    let err = run_update(&mut inst, &q)
        .0
        .expect_err("panic reported as an error");
    assert!(
        err.contains(&format!("status {}", priostack_abi::PS_ERR_PANIC))
            && err.contains("injected panic"),
        "{err}"
    );
    let err = run_update(&mut inst, &q).0.expect_err("poisoned");
    assert!(err.contains("poisoned"), "{err}");
    // A panic in new() is contained too.
    let text = "[[task]]\nname = \"t\"\nparams = { fault = \"panic_in_new\" }\n";
    let err = create(
        Plugin::load(&plugin("faulty")).unwrap(),
        &r,
        text,
        &toml::Value::Table(Default::default()),
    )
    .err()
    .unwrap();
    assert!(
        err.contains("injected panic in new") && err.contains("status 2"),
        "{err}"
    );
}

#[test]
fn params_errors_carry_file_line_column() {
    let r = robot();
    let text = "[robot]\n\n[[task]]\nname = \"t\"\nparams = { gain = \"high\", activation = { on = 1.0, full = 2.0 } }\n";
    let err = create(
        Plugin::load(&plugin("contact")).unwrap(),
        &r,
        text,
        &toml::Value::Table(Default::default()),
    )
    .err()
    .unwrap();
    assert!(
        err.contains("stack.toml:5:19") && err.contains("task `t`"),
        "{err}"
    );
}

#[test]
fn instance_keeps_its_library_alive() {
    let p = Plugin::load(&plugin("faulty")).unwrap();
    let r = robot();
    let text = "[[task]]\nname = \"t\"\nparams = { fault = \"none\" }\n";
    let mut inst = create(p.clone(), &r, text, &toml::Value::Table(Default::default())).unwrap();
    assert_eq!(std::sync::Arc::strong_count(&p), 2);
    drop(p);
    // The library is still mapped: calling into it works.
    let (res, b, rows) = run_update(&mut inst, &[0.0; 7]);
    res.unwrap();
    assert_eq!((rows, b.jac[0]), (1, 1.0));
}
