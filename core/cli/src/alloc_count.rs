//! Process-wide allocation counting for `priostack bench`.
//!
//! Each plugin is a cdylib with its own Rust allocator that calls libc's
//! `malloc` directly, so a `#[global_allocator]` in the binary would miss
//! them. On glibc the binary instead defines the libc allocation functions
//! itself (exported with `-rdynamic`, see build.rs): the dynamic linker binds
//! every library's calls to these, which count while counting is on and
//! forward to glibc's internal implementations. Elsewhere nothing is counted
//! and [`supported`] is false.

#[cfg(all(target_os = "linux", target_env = "gnu"))]
mod imp {
    use std::ffi::c_void;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

    pub static COUNTING: AtomicBool = AtomicBool::new(false);
    pub static ALLOCS: AtomicU64 = AtomicU64::new(0);

    unsafe extern "C" {
        fn __libc_malloc(size: usize) -> *mut c_void;
        fn __libc_calloc(n: usize, size: usize) -> *mut c_void;
        fn __libc_realloc(p: *mut c_void, size: usize) -> *mut c_void;
        fn __libc_memalign(align: usize, size: usize) -> *mut c_void;
        fn __libc_free(p: *mut c_void);
    }

    #[inline]
    fn count() {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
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
    /// libc's `free` contract.
    #[unsafe(no_mangle)]
    pub unsafe extern "C" fn free(p: *mut c_void) {
        // SAFETY: as above.
        unsafe { __libc_free(p) }
    }
}

/// True when allocations of the whole process (plugins included) are counted.
pub fn supported() -> bool {
    cfg!(all(target_os = "linux", target_env = "gnu"))
}

/// Runs `f` and returns its result with the number of allocations made
/// meanwhile by any thread (0 when not [`supported`]).
pub fn counted<T>(f: impl FnOnce() -> T) -> (T, u64) {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::sync::atomic::Ordering;
        let before = imp::ALLOCS.load(Ordering::SeqCst);
        imp::COUNTING.store(true, Ordering::SeqCst);
        let r = f();
        imp::COUNTING.store(false, Ordering::SeqCst);
        (r, imp::ALLOCS.load(Ordering::SeqCst) - before)
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        (f(), 0)
    }
}
