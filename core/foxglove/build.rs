//! Export the test binaries' symbols dynamically so `tests/live.rs` can
//! interpose `malloc` for the plugin libraries too.
fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-link-arg-tests=-rdynamic");
    }
}
