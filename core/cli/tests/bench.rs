//! `priostack bench` as a user runs it: a short run writes JSON of the
//! documented shape with values that are consistent with each other (no
//! wall-clock thresholds: only orderings and invariants).

use std::process::Command;

mod common;
use common::{plugin_dirs, repo};

#[test]
fn bench_writes_percentiles_stages_allocations_and_rate() {
    let dir = std::env::temp_dir().join(format!("priostack-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json_path = dir.join("bench.json");
    let o = Command::new(env!("CARGO_BIN_EXE_priostack"))
        .args([
            "bench",
            "configs/stacks/proxy_tact.toml",
            "--seconds",
            "0.6",
        ])
        .arg("--json")
        .arg(&json_path)
        .current_dir(repo())
        .env("PRIOSTACK_PLUGIN_PATH", plugin_dirs())
        .output()
        .expect("run priostack");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();

    let c = &v["cycle_us"];
    let get = |k: &str| c[k].as_f64().unwrap_or_else(|| panic!("cycle_us.{k}: {c}"));
    let (p50, p99, p999, max) = (get("p50"), get("p99"), get("p999"), get("max"));
    assert!(p50 > 0.0, "{c}");
    assert!(p50 <= p99 && p99 <= p999 && p999 <= max, "not ordered: {c}");

    let stages = v["stages_us"].as_object().expect("stages_us object");
    for k in [
        "kinematics",
        "perception",
        "tasks",
        "composition",
        "limits",
        "task.contact",
        "task.trajectory",
        "task.avoid",
    ] {
        let s = stages
            .get(k)
            .and_then(|x| x.as_f64())
            .unwrap_or_else(|| panic!("stage {k} missing: {stages:?}"));
        assert!(s.is_finite() && s >= 0.0, "{k} = {s}");
    }
    // Kinematics and composition run every cycle, so their medians are real times.
    assert!(stages["kinematics"].as_f64().unwrap() > 0.0);
    assert!(stages["composition"].as_f64().unwrap() > 0.0);
    // The stages are parts of the cycle (medians of parts need not add up, but
    // none can exceed the whole cycle's maximum).
    for (k, s) in stages {
        assert!(s.as_f64().unwrap() <= max, "{k} = {s} > cycle max {max}");
    }

    assert_eq!(v["rate_hz"].as_f64(), Some(1000.0));
    assert_eq!(v["cycles"].as_u64(), Some(600), "0.6 s at 1 kHz");
    let allocs = v["allocations_per_cycle"].as_f64().expect("allocations");
    assert_eq!(allocs, 0.0, "the steady-state cycle allocates nothing");
    let frames = v["perception_on_new_frame_us"]["frames"].as_u64().unwrap();
    assert!(
        frames >= 10,
        "skin (20 Hz) and ToF (15 Hz) frames arrived: {frames}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_refuses_a_non_positive_duration() {
    let o = Command::new(env!("CARGO_BIN_EXE_priostack"))
        .args(["bench", "configs/stacks/proxy_tact.toml", "--seconds", "0"])
        .current_dir(repo())
        .env("PRIOSTACK_PLUGIN_PATH", plugin_dirs())
        .output()
        .expect("run priostack");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--seconds"), "{err}");
}
