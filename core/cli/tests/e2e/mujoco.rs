//! MuJoCo as the plant (`examples/mujoco_plant/plant.py`, `mujoco` from
//! PyPI) and `priostack run --sim-time` as the controller: two processes in
//! simulated time (`docs/PAYLOADS.md`, "Sim time"), over iceoryx2 and over
//! zenoh. The reach completes, a second run with the same seed repeats the
//! first bit for bit, and a plant that misbehaves (stamps going backwards,
//! duplicated or unordered sequences, a wrong DoF, a sensor or the whole
//! plant going silent) meets the usual refusals and freshness policies,
//! judged in simulated time.

use super::*;

/// One sim-time run: the paper's stack (short reach) with the MuJoCo plant
/// on `transport`; `plant_extra` goes to the plant. Returns the run's
/// output and JSON summary (`Null` when it wrote none), the plant's output
/// and summary, and the plant's command log.
struct SimTimeRun {
    run: Output,
    summary: Value,
    plant: Output,
    truth: Value,
    commands: String,
    log: PathBuf,
}

fn sim_time_run(name: &str, transport: &str, plant_extra: &[&str]) -> SimTimeRun {
    let dir = temp_dir(&format!("mujoco-{name}"));
    let prefix = format!("mj{}{name}", std::process::id());
    let stack = stack_variant(&dir, "proxy_tact.toml", &prefix, transport);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (summary, truth, log) = (
        dir.join("run.json"),
        dir.join("plant.json"),
        dir.join("commands.csv"),
    );
    let mut run = priostack();
    run.args(["run", stack.to_str().unwrap(), "--sim-time"])
        .args(["--listen", &endpoint, "--plant-timeout", "3"])
        .args(["--json", summary.to_str().unwrap()])
        .args(["--startup-timeout", "60"]);
    let run = start(run, "run --sim-time");
    let mut plant = Command::new(python());
    plant
        .arg(repo().join("examples/mujoco_plant/plant.py"))
        .args(["--stack", stack.to_str().unwrap()])
        .args(["--start", "1", "--seed", "7", "--seconds", "60"])
        .args(["--transport", transport])
        .args(["--summary", truth.to_str().unwrap()])
        .args(["--command-log", log.to_str().unwrap()])
        .args(plant_extra);
    if transport == "zenoh" {
        plant.args(["--zenoh-connect", &endpoint]);
    }
    let plant = start(plant, "mujoco plant");
    let run = run.finish(Duration::from_secs(180));
    let plant = plant.finish(Duration::from_secs(60));
    let read = |p: &Path| {
        std::fs::read_to_string(p)
            .ok()
            .and_then(|s| serde_json::from_str(&s).ok())
            .unwrap_or(Value::Null)
    };
    SimTimeRun {
        summary: read(&summary),
        truth: read(&truth),
        commands: std::fs::read_to_string(&log).unwrap_or_default(),
        log,
        run,
        plant,
    }
}

impl SimTimeRun {
    fn describe(&self) -> String {
        format!(
            "run: {}\n{}\nplant: {}\n{}\nrun summary: {}\nplant summary: {}",
            self.run.status,
            text(&self.run),
            self.plant.status,
            text(&self.plant),
            self.summary,
            self.truth
        )
    }

    /// The plant's command log as (sequence, flags, q̇) rows (the columns
    /// of sim-robot's).
    fn command_rows(&self) -> Vec<(u64, u32, Vec<f64>)> {
        command_log(&self.log)
    }
}

/// The reach completes in simulated time; every command answered its
/// state (sample age of the joint state 0 in controller time); the same
/// seed gives the same commands, bit for bit; and over zenoh too.
#[test]
fn mujoco_plant_in_sim_time_completes_the_reach_and_repeats_it_bit_for_bit() {
    let a = sim_time_run("a", "iceoryx2", &[]);
    let d = a.describe();
    assert!(a.run.status.success(), "{d}");
    assert!(a.plant.status.success(), "{d}");
    assert_eq!(a.summary["done"], true, "{d}");
    assert_eq!(a.summary["clock"], "sim", "{d}");
    assert_eq!(a.summary["status"], "Running", "no safe stop: {d}");
    let t = a.summary["paper"]["t"]
        .as_f64()
        .expect("the reach was timed");
    assert!((5.0..30.0).contains(&t), "reach took {t} s: {d}");
    // The controller's clock is the plant's: each command carries its
    // state's stamp, so the joint state is 0 ms old at command time, and
    // the sensors (20 Hz skin, 15 Hz ToF) at most one frame period old.
    let ages = &a.summary["sample_age_ms"];
    // (0 is recorded in the histogram's smallest bucket, 1 ns.)
    assert!(ages["joints"]["max"].as_f64().unwrap() <= 1e-6, "{d}");
    assert!(ages["skin"]["max"].as_f64().unwrap() <= 50.0 + 1e-6, "{d}");
    assert!(
        ages["tof"]["max"].as_f64().unwrap() <= 1000.0 / 15.0 + 1.0,
        "{d}"
    );
    // One command per state, every state answered; the controller's extra
    // cycles are the plant's first state published again while the
    // controller was not yet listening.
    let rows = a.command_rows();
    let cycles = a.summary["cycles"].as_u64().unwrap();
    let n = rows.len() as u64;
    assert!(
        cycles >= n && cycles - n < 100,
        "{n} commands, {cycles} cycles: {d}"
    );
    assert_eq!(a.truth["states_unanswered"].as_u64(), Some(0), "{d}");
    assert_eq!(a.truth["commands_received"].as_u64(), Some(n), "{d}");
    assert_steps_within_qdd_max(&rows);

    let b = sim_time_run("b", "iceoryx2", &[]);
    assert!(b.run.status.success(), "{}", b.describe());
    // Bit for bit but for the first column: each run of the controller
    // publishes under an id of its own.
    let without_publisher = |log: &str| -> Vec<String> {
        log.lines()
            .map(|l| l.split_once(',').map_or("", |(_, rest)| rest).to_owned())
            .collect()
    };
    assert!(n > 5000, "{n} commands: {d}");
    assert_eq!(
        without_publisher(&a.commands),
        without_publisher(&b.commands),
        "same seed, same commands (stamps, sequences, flags, q̇)"
    );
    assert_eq!(a.summary["paper"], b.summary["paper"]);
    assert_eq!(a.truth["t_contact_s"], b.truth["t_contact_s"]);

    let z = sim_time_run("z", "zenoh", &[]);
    let dz = z.describe();
    assert!(z.run.status.success(), "{dz}");
    assert_eq!(z.summary["done"], true, "{dz}");
    assert_eq!(z.summary["paper"]["t"], a.summary["paper"]["t"], "{dz}");
}

/// A plant that misbehaves in sim time: the refusals and freshness policies
/// of any other publisher apply, judged in simulated time.
#[test]
fn a_misbehaving_plant_meets_the_refusals_and_freshness_policies_in_sim_time() {
    // A state stamped before the previous one, one with the previous
    // state's sequence and one with a sequence two below it: each is
    // discarded and counted once (by the runtime or, for the repeated
    // sequence, already by the port), its q is not used, the controller's
    // clock does not go back, and the reach goes on to completion.
    for fault in ["stamp-backwards", "duplicate", "unordered"] {
        let r = sim_time_run(fault, "iceoryx2", &["--fault", fault, "--fault-at", "2"]);
        let d = r.describe();
        assert!(r.run.status.success(), "{fault}: {d}");
        assert_eq!(r.summary["done"], true, "{fault}: {d}");
        let rejected = r.summary["faults"]["rejected_samples"].as_u64().unwrap();
        let discarded = r.summary["inputs"]["joints"]["duplicates"]
            .as_u64()
            .unwrap();
        // At 2 s the plant also publishes a skin and a ToF frame, stamped
        // 2 s: after the state stamped 1.995 s is refused the controller's
        // clock is still at 1.999 s, so those two are in its future and
        // refused too (and never offered again).
        let expected = if fault == "stamp-backwards" { 3 } else { 1 };
        assert_eq!(rejected + discarded, expected, "{fault}: {d}");
        // The repeated sequence starts no cycle, the state stamped back is
        // answered at the controller's clock (not its own stamp): the plant
        // waits for each in vain; the out-of-order state is answered from
        // the last accepted one.
        let unanswered = if fault == "unordered" { 0 } else { 1 };
        assert_eq!(
            r.truth["states_unanswered"].as_u64(),
            Some(unanswered),
            "{fault}: {d}"
        );
        assert_steps_within_qdd_max(&r.command_rows());
    }

    // A state with a joint too few: the robot stops safely.
    let r = sim_time_run(
        "dof",
        "iceoryx2",
        &["--fault", "wrong-dof", "--fault-at", "2"],
    );
    let d = r.describe();
    assert_eq!(r.run.status.code(), Some(3), "safe stop: {d}");
    assert_steps_within_qdd_max(&r.command_rows());

    // The skin falls silent at 2 s: stale after its `max_age_ms` of
    // simulated time, `on_stale = "stop"`.
    let r = sim_time_run(
        "skin",
        "iceoryx2",
        &["--fault", "stop-skin", "--fault-at", "2"],
    );
    let d = r.describe();
    assert_eq!(r.run.status.code(), Some(3), "safe stop: {d}");
    assert!(
        r.summary["stop_reason"]
            .as_str()
            .unwrap_or("")
            .contains("skin"),
        "{d}"
    );
    // Its last frame is stamped 1.95 s; the test stacks allow 1000 ms
    // (`stack_variant`): stale at 2.95 s of simulated time, then the stop's
    // few cycles of deceleration.
    let stopped = r.summary["time_s"].as_f64().unwrap();
    assert!(
        (2.95..3.2).contains(&stopped),
        "stale at 2.95 s of sim time: {d}"
    );
    assert_steps_within_qdd_max(&r.command_rows());

    // The ToF ring falls silent: `on_stale = "drop_task"` takes only the
    // avoidance out while the input is stale; the reach completes. Its
    // last frame is stamped 1.934 s (15 Hz), so every cycle from 2.935 s of
    // simulated time on is a stale one.
    let r = sim_time_run(
        "tof",
        "iceoryx2",
        &["--fault", "stop-tof", "--fault-at", "2"],
    );
    let d = r.describe();
    assert!(r.run.status.success(), "{d}");
    assert_eq!(r.summary["done"], true, "{d}");
    let end = r.summary["time_s"].as_f64().unwrap();
    let stale = r.summary["faults"]["stale_cycles"].as_f64().unwrap();
    assert!(
        (stale - (end - 2.934) * 1e3).abs() <= 3.0,
        "{stale} stale cycles: {d}"
    );

    // The whole plant stops: after --plant-timeout of wall time the run
    // ends with an error naming the joint-state topic, and reports what ran
    // until then (its clock stopped with the plant's, at 1.999 s).
    let r = sim_time_run(
        "silent",
        "iceoryx2",
        &["--fault", "stop", "--fault-at", "2"],
    );
    let d = r.describe();
    assert_eq!(r.run.status.code(), Some(1), "{d}");
    let err = String::from_utf8_lossy(&r.run.stderr);
    assert!(err.contains("joint_state"), "{d}");
    assert_eq!(r.summary["end"], "plant_silent", "{d}");
    assert_eq!(r.summary["time_s"].as_f64(), Some(1.999), "{d}");
}

/// The plant's own checks (`examples/mujoco_plant/selftest.py`): its model
/// loads with the vendored inertials in the URDF's frames, holds still
/// under gravity compensation, agrees with an independent numpy URDF chain
/// and with `priostack robot` (the controller's kinematics) to 1e-9 on every
/// link, its skin and ToF models read what the geometry says, and its
/// lockstep protocol is deterministic against a fake controller.
#[test]
fn the_mujoco_plant_agrees_with_priostacks_kinematics_and_its_own_checks() {
    let o = Command::new(python())
        .arg(repo().join("examples/mujoco_plant/selftest.py"))
        .args([
            "model",
            "menagerie",
            "hold",
            "fk",
            "fk-priostack",
            "skin",
            "tof",
            "lockstep",
        ])
        .env("PRIOSTACK", env!("CARGO_BIN_EXE_priostack"))
        .output()
        .unwrap();
    let out = text(&o);
    println!("{out}");
    assert!(o.status.success(), "{out}");
    assert!(out.contains("0 failure(s)"), "{out}");
    assert!(out.contains("every frame: max |diff|"), "{out}");
}
