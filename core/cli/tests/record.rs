//! `priostack sim --record` and `priostack replay`, as a user runs them.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{priostack, repo};

fn out(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("priostack-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Record `stack` from `start` for `seconds` simulated seconds.
fn record(stack: &str, start: &str, seconds: &str, file: &Path) {
    let figs = scratch("figs");
    let o = priostack(&[
        "sim",
        stack,
        "--start",
        start,
        "--timeout",
        seconds,
        "--out",
        figs.to_str().unwrap(),
        "--record",
        file.to_str().unwrap(),
    ]);
    // A short recording ends on its timeout: exit code 5, the run recorded.
    assert_eq!(o.status.code(), Some(5), "{}", out(&o));
    assert!(out(&o).contains("recorded:"), "{}", out(&o));
}

/// Messages per topic, decoded, in file order.
fn messages(file: &Path) -> BTreeMap<String, Vec<Value>> {
    let bytes = std::fs::read(file).unwrap();
    let mut by_topic: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        // The Foxglove view's channels in Foxglove's protobuf schemas
        // (checked by examples/foxglove/check_recording.py).
        if m.channel.message_encoding == "protobuf" {
            assert_eq!(schema.encoding, "protobuf", "{}", m.channel.topic);
            assert!(schema.name.starts_with("foxglove.") && !schema.data.is_empty());
            continue;
        }
        assert_eq!(m.channel.message_encoding, "json", "{}", m.channel.topic);
        assert_eq!(schema.encoding, "jsonschema", "{}", m.channel.topic);
        let s: Value = serde_json::from_slice(&schema.data).expect("schema is JSON");
        assert_eq!(s["type"], "object", "{}", schema.name);
        assert!(s["$schema"].as_str().unwrap().contains("json-schema.org"));
        // Every required property of the schema is present in the message.
        let v: Value = serde_json::from_slice(&m.data).expect("message is JSON");
        for r in s["required"].as_array().into_iter().flatten() {
            assert!(
                v.get(r.as_str().unwrap()).is_some(),
                "{}: missing {r}",
                m.channel.topic
            );
        }
        by_topic.entry(m.channel.topic.clone()).or_default().push(v);
    }
    by_topic
}

fn summary_counts(file: &Path) -> BTreeMap<String, u64> {
    let bytes = std::fs::read(file).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    let stats = summary.stats.expect("statistics");
    stats
        .channel_message_counts
        .iter()
        .map(|(id, n)| (summary.channels[id].topic.clone(), *n))
        .collect()
}

fn with_changed(stack: &str, from: &str, to: &str, name: &str) -> PathBuf {
    // In the same folder so its relative paths resolve the same way.
    let src = repo().join(stack);
    let text = std::fs::read_to_string(&src).unwrap();
    assert_eq!(text.matches(from).count(), 1, "{from} in {stack}");
    let dst = src.with_file_name(format!("_{}_{name}", std::process::id()));
    std::fs::write(&dst, text.replace(from, to)).unwrap();
    dst
}

#[test]
fn proxy_tact_recording_is_valid_mcap_and_replays_bit_exactly() {
    let file = scratch("proxy_tact.mcap");
    record("configs/stacks/proxy_tact.toml", "1", "5", &file);

    let counts = summary_counts(&file);
    let msgs = messages(&file);
    let cycles = &msgs["/priostack/cycle"];
    assert_eq!(cycles.len(), 5000, "1 kHz for 5 s");
    assert_eq!(counts["/priostack/cycle"], 5000);
    assert_eq!(counts["/priostack/stack"], 1);
    // joint_state is new every cycle; monitoring at the stack's 50 Hz.
    assert_eq!(counts["/priostack/input/joints"], 5000);
    assert_eq!(counts["/priostack/monitor"], 250);
    // The ring publishes at 15 Hz: new ToF frames only, strictly increasing sequences.
    let tof = &msgs["/priostack/input/tof"];
    assert!((70..=80).contains(&tof.len()), "{} ToF frames", tof.len());
    assert_eq!(counts["/priostack/input/tof"], tof.len() as u64);
    let seqs: Vec<u64> = tof
        .iter()
        .map(|m| m["sequence"].as_u64().unwrap())
        .collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
    assert_eq!(tof[0]["kind"], "tof");
    assert!(!tof[0]["distance_mm"].as_array().unwrap().is_empty());
    assert_eq!(
        tof[0]["distance_mm"].as_array().unwrap().len(),
        tof[0]["status"].as_array().unwrap().len()
    );
    // Cycles are numbered 1.. and carry 7 joints each way.
    for (i, c) in cycles.iter().enumerate() {
        assert_eq!(c["cycle"].as_u64(), Some(i as u64 + 1));
        assert_eq!(c["q"].as_array().unwrap().len(), 7);
        assert_eq!(c["command"].as_array().unwrap().len(), 7);
    }
    let stack = &msgs["/priostack/stack"][0];
    assert_eq!(
        stack["text"].as_str().unwrap(),
        std::fs::read_to_string(repo().join("configs/stacks/proxy_tact.toml")).unwrap()
    );
    assert_eq!(stack["record"]["format"], "priostack.record/1");

    let o = priostack(&["replay", file.to_str().unwrap()]);
    assert!(o.status.success(), "{}", out(&o));
    assert!(
        out(&o).contains("5000 cycles, all commands bit-identical"),
        "{}",
        out(&o)
    );

    // A different trajectory gain changes the command as soon as it moves.
    let changed = with_changed(
        "configs/stacks/proxy_tact.toml",
        "gain = 2.0,",
        "gain = 2.5,",
        "gain25.toml",
    );
    let o = priostack(&["replay", file.to_str().unwrap(), changed.to_str().unwrap()]);
    std::fs::remove_file(&changed).unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", out(&o));
    let text = out(&o);
    let line = text
        .lines()
        .find(|l| l.starts_with("commands differ from cycle "))
        .unwrap_or_else(|| panic!("{text}"));
    // Name the cycle, and check the values against the recording.
    let cycle: usize = line["commands differ from cycle ".len()..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=5000).contains(&cycle), "{line}");
    let joint: usize = line
        .split("joint ")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let recorded: f64 = line
        .split("recorded ")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(
        recorded.to_bits(),
        cycles[cycle - 1]["command"][joint]
            .as_f64()
            .unwrap()
            .to_bits(),
        "{line}"
    );
    std::fs::remove_file(&file).unwrap();
}

#[test]
fn tactile_contacts_are_recorded_and_replayed() {
    // Start 2 of tact.toml reaches its first skin contact at about 48.1 s and
    // the contact task acts from about 48.8 s.
    let file = scratch("tact.mcap");
    record("configs/stacks/tact.toml", "2", "50", &file);
    let msgs = messages(&file);
    let skin = &msgs["/priostack/input/skin"];
    // The skin publishes at 20 Hz.
    assert!(
        (980..=1020).contains(&skin.len()),
        "{} skin frames",
        skin.len()
    );
    assert_eq!(skin[0]["kind"], "tactile");
    let with_contacts = msgs["/priostack/monitor"]
        .iter()
        .filter(|m| !m["contacts"].as_array().unwrap().is_empty())
        .count();
    assert!(
        with_contacts > 10,
        "{with_contacts} monitoring states with contacts"
    );

    let o = priostack(&["replay", file.to_str().unwrap()]);
    assert!(o.status.success(), "{}", out(&o));
    assert!(
        out(&o).contains("50000 cycles, all commands bit-identical"),
        "{}",
        out(&o)
    );

    // A different contact gain only matters once the skin feels something: the
    // first difference comes after the first contact, so the replayed skin
    // frames are what drive the contact task.
    let changed = with_changed(
        "configs/stacks/tact.toml",
        "gain = 5e-6,",
        "gain = 6e-6,",
        "contact_gain.toml",
    );
    let o = priostack(&["replay", file.to_str().unwrap(), changed.to_str().unwrap()]);
    std::fs::remove_file(&changed).unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", out(&o));
    let text = out(&o);
    let t: f64 = text
        .split("(t = ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    assert!(t > 47.0 && t < 50.0, "{text}");
    std::fs::remove_file(&file).unwrap();
}
