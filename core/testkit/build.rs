//! Extract the Rust code blocks of docs/PLUGIN_GUIDE.md into
//! `$OUT_DIR/guide_blocks.rs`, one module per block, so that
//! `tests/guide.rs` compiles them (and runs their `#[test]`s) under the
//! ordinary test runner, which does not run doctests.
fn main() {
    let guide = std::path::Path::new("../../docs/PLUGIN_GUIDE.md");
    println!("cargo:rerun-if-changed={}", guide.display());
    let text = std::fs::read_to_string(guide).unwrap_or_default();
    let mut out = String::new();
    let mut block: Option<String> = None;
    let mut k = 0;
    for line in text.lines() {
        match &mut block {
            None if line.trim_start() == "```rust" => block = Some(String::new()),
            None => {}
            Some(_) if line.trim_start() == "```" => {
                let code = block.take().unwrap_or_default();
                out.push_str(&format!(
                    "#[allow(dead_code, unused_imports)]\nmod guide_block_{k} {{\n{code}}}\n"
                ));
                k += 1;
            }
            Some(b) => {
                b.push_str(line);
                b.push('\n');
            }
        }
    }
    out.push_str(&format!("pub const RUST_BLOCKS: usize = {k};\n"));
    let dest = std::path::Path::new(&std::env::var("OUT_DIR").unwrap()).join("guide_blocks.rs");
    std::fs::write(dest, out).unwrap();
}
