//! Counting heap allocations, including those inside plugin libraries: the
//! one implementation behind `priostack bench` (whole process), the
//! allocation-freedom test of the cycle (whole process) and the plugin
//! testkit (one thread, so parallel tests do not disturb each other).
//!
//! A plugin is a `cdylib` with its own copy of Rust's allocator shim, which
//! calls libc's `malloc` directly; a C or C++ plugin calls `malloc` or
//! `operator new` (which calls `malloc`). A `#[global_allocator]` sees none
//! of these. So this crate *defines* the libc allocation entry points in the
//! executable that links it (glibc only): the dynamic linker binds every
//! library's `malloc` to the executable's definition first (link the
//! executable with `-rdynamic` so it exports them), and these count, when
//! counting is on, and forward to glibc's internal `__libc_*` functions.
//! Elsewhere nothing is counted and [`SUPPORTED`] is false.
//!
//! Soundness: a count of zero only means something if the counter sees the
//! allocations. [`interposed`] checks that the executable's own `malloc` is
//! counted; callers also check that a plugin's `create` (which allocates its
//! instance) is counted, so a set-up where a library's `malloc` is not routed
//! here fails instead of passing silently.
//!
//! The per-thread flag and count are `const`-initialised thread-locals
//! without destructors, so reading them never allocates.

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

static PROCESS_COUNTING: AtomicBool = AtomicBool::new(false);
static PROCESS_COUNT: AtomicU64 = AtomicU64::new(0);

/// Whether this platform's allocations can be counted (Linux with glibc).
pub const SUPPORTED: bool = cfg!(all(target_os = "linux", target_env = "gnu"));

#[inline]
fn count() {
    if PROCESS_COUNTING.load(Ordering::Relaxed) {
        PROCESS_COUNT.fetch_add(1, Ordering::Relaxed);
    }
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

/// Run `f` and return its result with the number of heap allocations made by
/// every thread of the process meanwhile (0 when not [`SUPPORTED`]). Calls
/// must not overlap (the counter is process-wide).
pub fn counted_process<T>(f: impl FnOnce() -> T) -> (T, u64) {
    keep_linked();
    let before = PROCESS_COUNT.load(Ordering::SeqCst);
    PROCESS_COUNTING.store(true, Ordering::SeqCst);
    let r = f();
    PROCESS_COUNTING.store(false, Ordering::SeqCst);
    (r, PROCESS_COUNT.load(Ordering::SeqCst) - before)
}

/// True when allocations made on this thread are counted (the interposed
/// `malloc` is the one the process uses).
pub fn interposed() -> bool {
    let ((), n) = counted(|| drop(std::hint::black_box(Box::new([0u8; 24]))));
    n >= 1
}

/// Reference the interposing functions so the linker keeps them in every
/// executable that uses this crate (an unreferenced object of an rlib would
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_this_threads_and_the_process_allocations() {
        if !SUPPORTED {
            return;
        }
        assert!(interposed(), "malloc is not interposed");
        let ((), n) = counted(|| {
            let v: Vec<Box<u64>> = (0..10).map(Box::new).collect();
            drop(std::hint::black_box(v));
        });
        // 10 boxes and the vector's buffer.
        assert_eq!(n, 11);
        let ((), none) = counted(|| std::hint::black_box(()));
        assert_eq!(none, 0);
        // Another thread's allocations: not this thread's, but the process's.
        let ((), mine) = counted(|| {
            std::thread::scope(|s| {
                s.spawn(|| drop(std::hint::black_box(vec![0u8; 64])));
            })
        });
        let ((), all) = counted_process(|| {
            std::thread::scope(|s| {
                s.spawn(|| drop(std::hint::black_box(vec![0u8; 64])));
            })
        });
        assert!(all > mine as u64, "process {all}, this thread {mine}");
    }
}
