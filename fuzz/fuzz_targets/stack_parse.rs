//! Any text through the stack-file parser and validator: an error with a
//! location or a stack, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use priostack_engine::config::Stack;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        // As if it sat next to the test fixtures, so their relative paths resolve.
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../core/engine/tests/fixtures/stacks/fuzz.toml"
        );
        let _ = Stack::from_str(text, Path::new(path));
    }
});
