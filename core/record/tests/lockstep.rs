//! Record a short lockstep run both ways (in-thread and through owned
//! `CycleRecord`s), read it back and replay it.

use priostack_engine::config::Stack;
use priostack_engine::cycle::{Runtime, Status};
use priostack_record::{CycleRecord, OwnedSample, Recorder, Replay, replay};
use priostack_sim::lockstep::Lockstep;
use priostack_sim::{Scene, SimConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn plugin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap().to_path_buf();
    let lib = format!(
        "{}contact{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    [deps.clone(), deps.parent().unwrap().to_path_buf()]
        .into_iter()
        .find(|d| d.join(&lib).is_file())
        .expect("plugin cdylibs next to the test")
}

/// One observed cycle: what the runtime was given and answered.
struct Seen {
    time: f64,
    q: Vec<f64>,
    command: Vec<f64>,
    status: Status,
    samples: Vec<Option<OwnedSample>>,
}

#[test]
fn both_writers_record_what_the_runtime_saw_and_it_replays_bit_exactly() {
    let dir =
        std::env::temp_dir().join(format!("priostack-record-lockstep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (file_a, file_b) = (dir.join("a.mcap"), dir.join("b.mcap"));
    // The plugin path is part of the recorded text, so replay finds this build's plugins.
    let path = repo("configs/stacks/proxy_tact.toml");
    let text = format!(
        "plugin_path = [{:?}]\n{}",
        plugin_dir().display().to_string(),
        std::fs::read_to_string(&path).unwrap()
    );
    let rt = Runtime::new(Stack::from_str(&text, &path).unwrap()).unwrap();
    let scene = Scene::load(&repo("configs/scenes/pick_place.toml")).unwrap();
    let config = SimConfig {
        seed: 7,
        dt: rt.dt(),
        ..SimConfig::default()
    };
    let mut ls = Lockstep::new(rt, scene, 0, config).unwrap();
    let mut rec_a = Recorder::create(&file_a, &ls.runtime).unwrap();
    let mut rec_b = Recorder::create(&file_b, &ls.runtime).unwrap();
    let mut last = vec![None; 3];
    let (mut owned, mut seen) = (Vec::new(), Vec::new());
    for _ in 0..400 {
        ls.control_with(|rt, time, q, samples| {
            rec_a
                .record_cycle(time, q, samples, rt.command(), rt.status())
                .unwrap();
            owned.push(CycleRecord::capture(
                time,
                q,
                samples,
                rt.command(),
                rt.status(),
                &mut last,
            ));
            seen.push(Seen {
                time,
                q: q.to_vec(),
                command: rt.command().to_vec(),
                status: rt.status(),
                samples: samples
                    .iter()
                    .map(|s| s.as_ref().map(OwnedSample::from_sample))
                    .collect(),
            });
        })
        .unwrap();
        ls.actuate();
    }
    for r in &owned {
        rec_b.write(r).unwrap();
    }
    assert_eq!((rec_a.cycles(), rec_b.cycles()), (400, 400));
    rec_a.finish().unwrap();
    rec_b.finish().unwrap();

    // capture copied exactly the samples whose sequence changed.
    let mut new_per_input = [0usize; 3];
    for (i, r) in owned.iter().enumerate() {
        for (k, s) in r.new_samples.iter().enumerate() {
            let prev = if i == 0 {
                None
            } else {
                seen[i - 1].samples[k].as_ref().map(|s| s.sequence)
            };
            let now = seen[i].samples[k].as_ref().map(|s| s.sequence);
            assert_eq!(
                s.is_some(),
                now.is_some() && now != prev,
                "cycle {i} input {k}"
            );
            new_per_input[k] += usize::from(s.is_some());
        }
    }
    // joints every cycle; skin (20 Hz) and ToF (15 Hz) a few times in 0.4 s.
    assert_eq!(new_per_input[0], 400);
    assert!((6..=10).contains(&new_per_input[1]), "{new_per_input:?}");
    assert!((4..=8).contains(&new_per_input[2]), "{new_per_input:?}");

    // The file gives back, bit for bit, what the runtime saw, from both writers.
    let ra = Replay::open(&file_a).unwrap();
    let rb = Replay::open(&file_b).unwrap();
    assert_eq!(ra.input_names(), ["joints", "skin", "tof"]);
    assert_eq!(ra.stack_text(), text);
    assert_eq!(
        ra.stack_file().canonicalize().unwrap(),
        path.canonicalize().unwrap()
    );
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let ca: Vec<_> = ra.cycles().unwrap().map(Result::unwrap).collect();
    let cb: Vec<_> = rb.cycles().unwrap().map(Result::unwrap).collect();
    assert_eq!(ca.len(), 400);
    assert_eq!(ca, cb);
    for (i, (c, s)) in ca.iter().zip(&seen).enumerate() {
        assert_eq!(c.cycle.cycle, i as u64 + 1);
        assert_eq!(c.cycle.time.to_bits(), s.time.to_bits());
        assert_eq!(bits(&c.cycle.q), bits(&s.q), "cycle {i}");
        assert_eq!(bits(&c.cycle.command), bits(&s.command), "cycle {i}");
        assert_eq!(c.cycle.status, Some(s.status));
        assert_eq!(c.samples, s.samples, "cycle {i}");
    }

    // Message counts in the summary match.
    let bytes = std::fs::read(&file_a).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let counts: BTreeMap<String, u64> = summary
        .stats
        .unwrap()
        .channel_message_counts
        .iter()
        .map(|(id, n)| (summary.channels[id].topic.clone(), *n))
        .collect();
    assert_eq!(counts["/priostack/cycle"], 400);
    assert_eq!(counts["/priostack/input/skin"], new_per_input[1] as u64);
    assert_eq!(counts["/priostack/input/tof"], new_per_input[2] as u64);

    for f in [&file_a, &file_b] {
        let report = replay(f, None).unwrap();
        assert_eq!(report.cycles, 400);
        assert_eq!(report.first_mismatch, None);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
