//! docs/PLUGIN_GUIDE.md stays true: its Rust blocks are compiled into this
//! test (by build.rs; their `#[test]`s run here), its C and C++ blocks are
//! compiled with the system compilers into plugins that must pass the
//! conformance checks, and its TOML blocks must parse.

include!(concat!(env!("OUT_DIR"), "/guide_blocks.rs"));

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// Fenced blocks of `lang` in the guide.
fn blocks(lang: &str) -> Vec<String> {
    let text = std::fs::read_to_string(repo().join("docs/PLUGIN_GUIDE.md")).unwrap();
    let mut out = Vec::new();
    let mut cur: Option<String> = None;
    for line in text.lines() {
        match &mut cur {
            None if line.trim_start() == format!("```{lang}") => cur = Some(String::new()),
            None => {}
            Some(_) if line.trim_start() == "```" => out.push(cur.take().unwrap()),
            Some(b) => {
                b.push_str(line);
                b.push('\n');
            }
        }
    }
    out
}

#[test]
fn every_fenced_block_has_a_checked_language() {
    let text = std::fs::read_to_string(repo().join("docs/PLUGIN_GUIDE.md")).unwrap();
    let mut open = false;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if let Some(lang) = t.strip_prefix("```") {
            if !open {
                assert!(
                    ["rust", "c", "cpp", "toml"].contains(&lang),
                    "PLUGIN_GUIDE.md:{}: block language `{lang}` is not checked by this test",
                    i + 1
                );
            }
            open = !open;
        }
    }
    assert!(!open, "unterminated block");
    assert_eq!(RUST_BLOCKS, blocks("rust").len());
    assert!(blocks("rust").len() >= 4, "the guide has its Rust examples");
}

fn compile(compiler: (&str, &str), std: &str, ext: &str, code: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("priostack-guide-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join(format!("{name}.{ext}"));
    std::fs::write(&src, code).unwrap();
    let out = dir.join(format!("lib{name}.so"));
    let cc = std::env::var(compiler.0).unwrap_or_else(|_| compiler.1.into());
    let status = Command::new(&cc)
        .args([
            std, "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC", "-I",
        ])
        .arg(repo().join("core/abi/include"))
        .arg("-o")
        .arg(&out)
        .arg(&src)
        .arg("-lm")
        .status()
        .unwrap();
    assert!(
        status.success(),
        "{cc} failed on the guide's {ext} block {name}"
    );
    out
}

#[test]
fn c_and_cpp_blocks_build_into_conforming_plugins() {
    let c = blocks("c");
    assert_eq!(c.len(), 1);
    let lib = compile(("CC", "cc"), "-std=c11", "c", &c[0], "guide_damp");
    let r = priostack_testkit::Conformance::new(&lib)
        .params("gain = 0.5")
        .assert();
    assert_eq!((r.name.as_str(), r.gradient_form), ("damp", true));
    let cpp = blocks("cpp");
    assert_eq!(cpp.len(), 1);
    let lib = compile(("CXX", "c++"), "-std=c++17", "cpp", &cpp[0], "guide_ws");
    let r = priostack_testkit::Conformance::new(&lib).assert();
    assert_eq!(r.name, "ws");
}

#[test]
fn toml_blocks_parse() {
    let t = blocks("toml");
    assert!(t.len() >= 2);
    for b in &t {
        b.parse::<toml::Table>()
            .unwrap_or_else(|e| panic!("guide TOML block does not parse: {e}\n{b}"));
    }
    let stack: toml::Table = t[1].parse().unwrap();
    assert_eq!(stack["task"].as_array().map(Vec::len), Some(2));
}
