//! The global allocator of the torqueloop processes: the system allocator, counted.
//!
//! Every request goes to `System` unchanged; the counters are what the reports show
//! (`loop_allocations`: the requests a hard thread made between its first and last cycle,
//! which must be none) and what a long run watches (`live_heap_bytes`, which a leak makes
//! grow). The hard path needs no help from the allocator: its ports copy into blackboards and
//! never loan.
//!
//! A binary installs it with
//! `#[global_allocator] static A: CountingAllocator = CountingAllocator;`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

static REQUESTS: AtomicU64 = AtomicU64::new(0);
/// Bytes requested and not yet freed (what a leak makes grow; RSS also counts fragmentation).
static LIVE_BYTES: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// This thread's requests (the loop measures its own thread only).
    static THREAD_REQUESTS: Cell<u64> = const { Cell::new(0) };
}

/// `System`, counting every request per process and per thread.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

/// Allocation requests made in this process so far (0 unless [`CountingAllocator`] is the
/// global allocator).
pub fn allocations() -> u64 {
    REQUESTS.load(Ordering::Relaxed)
}

/// Heap bytes in use now: requested and not yet freed (0 unless [`CountingAllocator`] is the
/// global allocator). A service whose `live_heap_bytes` stays flat over hours does not leak.
pub fn live_heap_bytes() -> u64 {
    LIVE_BYTES.load(Ordering::Relaxed)
}

#[inline]
fn note_request(bytes: usize) {
    REQUESTS.fetch_add(1, Ordering::Relaxed);
    LIVE_BYTES.fetch_add(bytes as u64, Ordering::Relaxed);
    // `try_with`: during thread teardown the counter is gone; the process count still moves.
    let _ = THREAD_REQUESTS.try_with(|n| n.set(n.get() + 1));
}

// SAFETY: every call is forwarded to `System` with the caller's arguments unchanged, so
// `System`'s guarantees are this allocator's; the counters are atomics and a thread-local
// `Cell`, which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_request(layout.size());
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which is `System.alloc`'s.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_request(layout.size());
        // SAFETY: as `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as u64, Ordering::Relaxed);
        // SAFETY: `ptr` came from `System` with `layout`, as the caller guarantees.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_request(new_size);
        LIVE_BYTES.fetch_sub(layout.size() as u64, Ordering::Relaxed);
        // SAFETY: `ptr` came from `System` with `layout`, and `new_size` is valid, as the
        // caller guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// The calling thread's request counter at one instant; subtract two to get what a stretch of
/// this thread's code did (other threads, such as the controller's swap-request worker, are
/// not counted).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct AllocationCounts {
    /// Allocation requests (`alloc`, `alloc_zeroed`, `realloc`).
    pub requests: u64,
}

impl AllocationCounts {
    /// This thread's counter now.
    pub fn now() -> Self {
        Self {
            requests: THREAD_REQUESTS.try_with(Cell::get).unwrap_or(0),
        }
    }

    /// What happened since `self` was taken.
    pub fn elapsed(self) -> Self {
        Self {
            requests: Self::now().requests - self.requests,
        }
    }
}
