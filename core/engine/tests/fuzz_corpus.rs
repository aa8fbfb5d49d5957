//! Replays the committed fuzz corpus (`fuzz/corpus/<target>/*`: seeds plus
//! what nightly `cargo fuzz` runs found) through the same entry points as the
//! fuzz targets in `fuzz/fuzz_targets`, on stable: no input may panic. The
//! seeds that are valid must still decode / parse, so a corpus that silently
//! became all-garbage (or a decoder that refuses everything) fails too.

mod common;

use common::repo;
use priostack_engine::config::Stack;
use priostack_engine::wire::{self, AlignedBuf, MsgType};
use std::path::{Path, PathBuf};

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = repo().join("fuzz/corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "empty corpus {}", dir.display());
    files
}

const TYPES: [MsgType; 5] = [
    MsgType::JointState,
    MsgType::JointCommand,
    MsgType::Tactile,
    MsgType::Tof,
    MsgType::Bytes,
];

#[test]
fn wire_decode_corpus_never_panics() {
    let mut decoded = 0;
    for path in corpus("wire_decode") {
        let data = std::fs::read(&path).unwrap();
        let mut buf = AlignedBuf::with_capacity(data.len());
        assert!(buf.set(&data));
        let r = std::panic::catch_unwind(|| {
            let _ = wire::header(buf.as_bytes());
            TYPES
                .iter()
                .filter(|t| wire::decode(buf.as_bytes(), **t).is_ok())
                .count()
        });
        let ok = r.unwrap_or_else(|_| panic!("{} panics the decoder", path.display()));
        assert!(ok <= 1, "{} decodes as {ok} types", path.display());
        decoded += ok;
    }
    assert!(decoded >= 5, "the five valid seeds decode ({decoded})");
}

#[test]
fn stack_parse_corpus_never_panics() {
    let at = repo().join("core/engine/tests/fixtures/stacks/fuzz.toml");
    let mut parsed = 0;
    for path in corpus("stack_parse") {
        let data = std::fs::read(&path).unwrap();
        let Ok(text) = std::str::from_utf8(&data) else {
            continue;
        };
        let r = std::panic::catch_unwind(|| Stack::from_str(text, Path::new(&at)).is_ok());
        if r.unwrap_or_else(|_| panic!("{} panics the stack parser", path.display())) {
            parsed += 1;
        }
    }
    assert!(parsed >= 4, "the valid fixtures parse ({parsed})");
}
