//! Export the test binaries' symbols dynamically so `tests/cycle_alloc.rs` can
//! interpose `malloc` for the plugin libraries too (see that test).
fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-link-arg-tests=-rdynamic");
    }
}
