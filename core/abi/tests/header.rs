//! The committed C header must be exactly what cbindgen generates from the Rust
//! types: C plugin authors build against the header, so drift would be a silent
//! ABI break. Regenerate with `PRIOSTACK_REGEN=1 cargo test -p priostack-abi`.

use std::path::Path;

#[test]
fn c_header_matches_rust_types() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(dir.join("src/lib.rs"))
        .generate()
        .expect("cbindgen generates the header");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let generated = String::from_utf8(generated).expect("utf-8 header");
    let path = dir.join("include/priostack_abi.h");
    if std::env::var_os("PRIOSTACK_REGEN").is_some() {
        std::fs::write(&path, &generated).expect("write header");
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} is out of date with core/abi/src/lib.rs; run `PRIOSTACK_REGEN=1 cargo test -p priostack-abi`",
        path.display()
    );
}

#[test]
fn header_carries_the_pinned_constants() {
    let header = include_str!("../include/priostack_abi.h");
    for line in [
        format!("#define PS_ABI_MAJOR {}", priostack_abi::ABI_MAJOR),
        format!("#define PS_ABI_MINOR {}", priostack_abi::ABI_MINOR),
        format!("#define PS_LAYOUT_HASH {}", priostack_abi::LAYOUT_HASH),
    ] {
        assert!(header.contains(&line), "header lacks `{line}`");
    }
}
