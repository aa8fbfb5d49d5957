//! Export the binary's symbols dynamically so `priostack-alloc-count` can
//! interpose libc's `malloc` for the plugin libraries too (`priostack bench`
//! counts the allocations of the whole process, not only of the binary).
fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux")
        && std::env::var("CARGO_CFG_TARGET_ENV").as_deref() == Ok("gnu")
    {
        println!("cargo:rustc-link-arg-bins=-rdynamic");
    }
}
