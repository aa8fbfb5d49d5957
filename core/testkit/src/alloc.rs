//! Counting every heap allocation made on the current thread, including those
//! inside plugin libraries.
//!
//! A plugin is a `cdylib` with its own copy of Rust's allocator shim, which
//! calls libc's `malloc` directly; a C or C++ plugin calls `malloc` or
//! `operator new` (which calls `malloc`). A `#[global_allocator]` in the test
//! binary sees none of these. So this module *defines* the libc allocation
//! entry points in the test executable (glibc only): the dynamic linker binds
//! every library's `malloc` to the executable's definition first, and these
//! count (when counting is on for the calling thread) and forward to glibc's
//! internal `__libc_*` functions.
//!
//! Soundness: a count of zero only means something if the counter sees the
//! plugin's allocations. [`interposed`] checks the test binary's own `malloc`
//! is counted, and the conformance check additionally requires that the
//! plugin's `create` (which allocates its instance: a Rust `Box`, a C
//! `malloc`) is counted, so a set-up where the plugin's `malloc` is not routed
//! here fails instead of passing silently.
//!
//! Counting is per thread (a `const`-initialised thread-local without
//! destructor, so reading it never allocates), so tests running in parallel
//! threads do not disturb each other.

use std::cell::Cell;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

/// Whether this platform's allocations can be counted (Linux with glibc).
pub const SUPPORTED: bool = cfg!(all(target_os = "linux", target_env = "gnu"));

#[inline]
fn count() {
    let _ = COUNTING.try_with(|c| {
        if c.get() {
            let _ = COUNT.try_with(|n| n.set(n.get() + 1));
        }
    });
}

/// Run `f` and return its result with the number of heap allocations made on
/// this thread meanwhile (by any library).
pub fn counted<T>(f: impl FnOnce() -> T) -> (T, usize) {
    keep_linked();
    COUNT.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, COUNT.with(|n| n.get()))
}

/// True when allocations made on this thread are counted (the interposed
/// `malloc` is the one the process uses).
pub fn interposed() -> bool {
    let ((), n) = counted(|| drop(std::hint::black_box(Box::new([0u8; 24]))));
    n >= 1
}

/// Reference the interposing functions so the linker keeps them in every
/// executable that uses the testkit (an unreferenced object of an rlib would
/// be dropped, and with it the interposition).
#[inline(never)]
fn keep_linked() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        std::hint::black_box(imp::malloc as *const () as usize);
        std::hint::black_box(imp::calloc as *const () as usize);
        std::hint::black_box(imp::realloc as *const () as usize);
        std::hint::black_box(imp::posix_memalign as *const () as usize);
        std::hint::black_box(imp::aligned_alloc as *const () as usize);
        std::hint::black_box(imp::memalign as *const () as usize);
        std::hint::black_box(imp::free as *const () as usize);
    }
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
mod imp {
    use super::count;
    use std::ffi::c_void;

    unsafe extern "C" {
        fn __libc_malloc(size: usize) -> *mut c_void;
        fn __libc_calloc(n: usize, size: usize) -> *mut c_void;
        fn __libc_realloc(p: *mut c_void, size: usize) -> *mut c_void;
        fn __libc_memalign(align: usize, size: usize) -> *mut c_void;
        fn __libc_free(p: *mut c_void);
    }

    /// # Safety
    /// libc's `malloc` contract.
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn malloc(size: usize) -> *mut c_void {
        count();
        // SAFETY: forwards to glibc's implementation with the caller's arguments.
        unsafe { __libc_malloc(size) }
    }

    /// # Safety
    /// libc's `calloc` contract.
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn calloc(n: usize, size: usize) -> *mut c_void {
        count();
        // SAFETY: as above.
        unsafe { __libc_calloc(n, size) }
    }

    /// # Safety
    /// libc's `realloc` contract.
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn realloc(p: *mut c_void, size: usize) -> *mut c_void {
        count();
        // SAFETY: as above.
        unsafe { __libc_realloc(p, size) }
    }

    /// # Safety
    /// libc's `posix_memalign` contract.
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn posix_memalign(
        out: *mut *mut c_void,
        align: usize,
        size: usize,
    ) -> i32 {
        count();
        // SAFETY: as above; `out` is the caller's valid pointer.
        unsafe {
            let p = __libc_memalign(align, size);
            if p.is_null() {
                return 12; // ENOMEM
            }
            *out = p;
        }
        0
    }

    /// # Safety
    /// libc's `aligned_alloc` contract.
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn aligned_alloc(align: usize, size: usize) -> *mut c_void {
        count();
        // SAFETY: as above.
        unsafe { __libc_memalign(align, size) }
    }

    /// # Safety
    /// libc's `memalign` contract.
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn memalign(align: usize, size: usize) -> *mut c_void {
        count();
        // SAFETY: as above.
        unsafe { __libc_memalign(align, size) }
    }

    /// # Safety
    /// libc's `free` contract.
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn free(p: *mut c_void) {
        // SAFETY: as above.
        unsafe { __libc_free(p) }
    }
}
