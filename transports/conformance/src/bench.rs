//! What the transports' input-path benches share: where criterion writes,
//! its medians, timing the variants in interleaved blocks, and the ratio
//! report that `scripts/perf_report.py` reads
//! (`<criterion>/<group>/interleaved.json`).

use std::path::{Path, PathBuf};
use std::time::Instant;

/// Criterion's output folder (its own rule, with `cargo metadata` replaced
/// by the bench executable's location, `target/<profile>/deps/<exe>`).
pub fn criterion_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("CRITERION_HOME") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(d).join("criterion");
    }
    let exe = std::env::current_exe().expect("bench executable");
    exe.ancestors()
        .nth(3)
        .map_or_else(|| PathBuf::from("target"), PathBuf::from)
        .join("criterion")
}

/// Criterion's median for `group/function`, ns, if it measured one.
pub fn criterion_median_ns(dir: &Path, group: &str, function: &str) -> Option<f64> {
    let p = dir.join(group).join(function).join("new/estimates.json");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()?;
    v["median"]["point_estimate"].as_f64()
}

/// True under `cargo bench` (which passes `--bench`); false under `cargo
/// test --benches` or `--list`, where criterion runs each function once and
/// nothing is timed.
pub fn timing_requested() -> bool {
    let args: Vec<String> = std::env::args().collect();
    args.iter().any(|a| a == "--bench") && !args.iter().any(|a| a == "--test" || a == "--list")
}

/// Interleaved blocks of each variant, `rounds` times: the median of the
/// per-block means, ns, so that load from other jobs on the machine hits
/// every variant alike (criterion measures one function after the other).
pub fn interleaved(variants: &mut [&mut dyn FnMut()], rounds: usize, block: usize) -> Vec<f64> {
    let mut per: Vec<Vec<f64>> = vec![Vec::with_capacity(rounds); variants.len()];
    for _ in 0..rounds {
        for (i, f) in variants.iter_mut().enumerate() {
            let t0 = Instant::now();
            for _ in 0..block {
                f();
            }
            per[i].push(t0.elapsed().as_nanos() as f64 / block as f64);
        }
    }
    per.into_iter()
        .map(|mut v| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect()
}

/// Print the ratio of each `(ours, baseline)` pair of `functions`, from
/// criterion's medians and from the `interleaved` ones, against `target`,
/// and write the interleaved medians to `<dir>/<group>/interleaved.json`.
pub fn report(
    dir: &Path,
    group: &str,
    functions: &[&str],
    interleaved: &[f64],
    pairs: &[(usize, usize)],
    target: f64,
) {
    for &(i, base) in pairs {
        let c = match (
            criterion_median_ns(dir, group, functions[i]),
            criterion_median_ns(dir, group, functions[base]),
        ) {
            (Some(a), Some(b)) => format!("{:.3} µs / {:.3} µs = {:.2}×", a / 1e3, b / 1e3, a / b),
            _ => "no criterion estimates".to_owned(),
        };
        println!(
            "ratio {group}: {} / {}: criterion medians {c}; interleaved medians {:.3} µs / {:.3} µs = {:.2}× (target ≤ {target}× raw)",
            functions[i],
            functions[base],
            interleaved[i] / 1e3,
            interleaved[base] / 1e3,
            interleaved[i] / interleaved[base],
        );
    }
    let medians: serde_json::Map<String, serde_json::Value> = functions
        .iter()
        .zip(interleaved)
        .map(|(f, ns)| {
            (
                (*f).to_owned(),
                serde_json::json!((ns * 10.0).round() / 10.0),
            )
        })
        .collect();
    let out = dir.join(group).join("interleaved.json");
    let json = serde_json::json!({ "median_ns": medians }).to_string() + "\n";
    if let Err(e) =
        std::fs::create_dir_all(dir.join(group)).and_then(|()| std::fs::write(&out, json))
    {
        println!("cannot write {}: {e}", out.display());
    }
}
