//! A counting global allocator. Install it in a test or a binary,
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;
//! ```
//!
//! and read how many heap allocations happened: on the calling thread
//! ([`allocations_during`], so tests running in parallel do not disturb each other) or in the
//! whole process ([`process_allocations`], for a service's steady state). Counting costs one
//! relaxed atomic add and one thread-local add per allocation; frees are not counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

/// The system allocator, counting every allocation (a `realloc` is counted as one: it may move).
pub struct CountingAllocator;

static PROCESS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static THREAD: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    PROCESS.fetch_add(1, Ordering::Relaxed);
    // `try_with`: the thread's counter may already be gone while the thread shuts down.
    let _ = THREAD.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations of the whole process so far (0 unless [`CountingAllocator`] is installed).
pub fn process_allocations() -> u64 {
    PROCESS.load(Ordering::Relaxed)
}

/// Allocations the calling thread made while running `f`.
pub fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = THREAD.with(Cell::get);
    f();
    THREAD.with(Cell::get) - before
}
