//! A third party builds from the documentation: a Python iceoryx2 process
//! (`examples/sensor_driver_python/create_services_first.py`, the PyPI
//! `iceoryx2` package only) creates every service of a stack with exactly
//! the settings `docs/PAYLOADS.md` documents, before priostack starts; then
//! `priostack run` opens all of them.

use priostack_iceoryx2::SERVICE;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Instant;

mod common;
use common::{priostack, python, repo, stack_variant, text};

fn script() -> PathBuf {
    repo().join("examples/sensor_driver_python/create_services_first.py")
}

#[test]
fn the_python_settings_are_the_transports() {
    // The driver holds them; create_services_first.py imports them.
    let text =
        std::fs::read_to_string(repo().join("examples/sensor_driver_python/driver.py")).unwrap();
    let value = |name: &str| -> usize {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{name} = ")))
            .unwrap_or_else(|| panic!("{name} in driver.py"));
        line.split('=')
            .nth(1)
            .unwrap()
            .split('#')
            .next()
            .unwrap()
            .trim()
            .parse()
            .unwrap()
    };
    assert_eq!(value("PAYLOAD_ALIGNMENT"), SERVICE.payload_alignment);
    assert_eq!(value("HISTORY_SIZE"), SERVICE.history_size);
    assert_eq!(
        value("SUBSCRIBER_MAX_BUFFER_SIZE"),
        SERVICE.subscriber_max_buffer_size
    );
    assert_eq!(
        value("SUBSCRIBER_MAX_BORROWED_SAMPLES"),
        SERVICE.subscriber_max_borrowed_samples
    );
    assert_eq!(value("MAX_PUBLISHERS"), SERVICE.max_publishers);
    assert_eq!(value("MAX_SUBSCRIBERS"), SERVICE.max_subscribers);
}

#[test]
fn services_a_python_process_created_first_with_the_documented_settings_are_opened() {
    let prefix = format!("third{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("priostack-{prefix}"));
    std::fs::create_dir_all(&dir).unwrap();
    // Monitoring off: this test is about the iceoryx2 services only.
    let stack_path = stack_variant(&dir, "proxy_tact.toml", &prefix, "iceoryx2");
    let stack = std::fs::read_to_string(&stack_path).unwrap();
    std::fs::write(
        &stack_path,
        stack.replace("enabled = true", "enabled = false"),
    )
    .unwrap();

    let mut creator = Command::new(python());
    creator.arg(script());
    for topic in ["joint_state", "skin", "tof", "command"] {
        creator
            .arg("--service")
            .arg(format!("{prefix}/panda/{topic}"));
    }
    let mut creator = creator
        .arg("--seconds")
        .arg("120")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start create_services_first.py");
    let mut lines = BufReader::new(creator.stdout.take().unwrap()).lines();
    let started = Instant::now();
    let first = lines.next().and_then(Result::ok).unwrap_or_default();
    assert_eq!(
        first,
        "created",
        "create_services_first.py said {first:?} after {:?}",
        started.elapsed()
    );

    let o = priostack(&[
        "run",
        stack_path.to_str().unwrap(),
        "--startup-timeout",
        "2",
    ]);
    let _ = creator.kill();
    let _ = creator.wait();
    let (out, err) = text(&o);
    // Every port opened: the run starts and waits for a joint state that
    // never comes (the script publishes nothing).
    assert!(out.contains("running"), "{out}{err}");
    assert!(
        err.contains(&format!(
            "no joint state on `{prefix}/panda/joint_state` within 2"
        )),
        "{out}{err}"
    );
    assert!(!err.contains("cannot open"), "{err}");
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
