//! What the fuzz targets share: an allocator that turns an oversized allocation into a
//! crash libFuzzer reports (with `--sanitizer none`, libFuzzer's own `-malloc_limit_mb`
//! has no hooks to work with; `-rss_limit_mb` still bounds the total).

use std::alloc::{GlobalAlloc, Layout, System};

/// Largest single allocation a target may make, bytes (256 MiB): every input the parsers
/// read is a file or a datagram of at most a few MB, so anything near this is a length
/// field taken on trust.
pub const MAX_ALLOCATION: usize = 256 << 20;

/// The system allocator, aborting (a libFuzzer crash, with the input saved) on any single
/// allocation above [`MAX_ALLOCATION`].
#[derive(Debug)]
pub struct LimitedAlloc;

fn check(size: usize) {
    if size > MAX_ALLOCATION {
        use std::io::Write;
        // format into a stack buffer: allocating here would recurse
        let mut buf = [0u8; 128];
        let mut w = &mut buf[..];
        let _ = writeln!(w, "softctl-fuzz: oversized allocation of {size} bytes");
        let n = 128 - w.len();
        let _ = std::io::stderr().write_all(&buf[..n]);
        std::process::abort();
    }
}

// SAFETY: forwards to the system allocator unchanged; only refuses (aborts) large sizes.
unsafe impl GlobalAlloc for LimitedAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        check(new_size);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Declares [`LimitedAlloc`] as the target's global allocator.
#[macro_export]
macro_rules! limit_allocations {
    () => {
        #[global_allocator]
        static ALLOC: $crate::LimitedAlloc = $crate::LimitedAlloc;
    };
}
