//! Counting every heap allocation made on the current thread, including those
//! inside plugin libraries: the conformance check's allocation test. The
//! implementation (libc allocator interposition) is `priostack-alloc-count`.

pub use priostack_alloc_count::{SUPPORTED, counted, interposed};
