//! A counting global allocator for the allocation tests (`inversion_allocates_nothing.rs`,
//! `mpc_allocations.rs`): every allocation and reallocation of the test binary adds one to
//! [`ALLOCATIONS`]; the memory itself comes from the system allocator, unchanged.
//!
//! The workspace denies `unsafe_code`; a test binary that includes this module allows it
//! at its root, because `GlobalAlloc` is an unsafe trait (this only forwards to `System`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Allocations and reallocations so far, in this test binary.
pub static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

/// The allocations counted so far.
pub fn allocations() -> usize {
    ALLOCATIONS.load(Ordering::SeqCst)
}

struct Counting;

// the only unsafe code of the tests: forwarding to the system allocator
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: forwarded unchanged to the system allocator
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: forwarded unchanged to the system allocator
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;
