//! The global allocator of the torqueloop processes: it counts, and it keeps the loop off
//! `malloc`.
//!
//! iceoryx2 0.10 heap-allocates one small reference-counted state per loaned sample (an `Rc` of
//! about 48 bytes in `ChunkMutSharedState::new`) and frees it when the sample is sent, so a loop
//! that publishes two samples per cycle asks for two small blocks per cycle. Such blocks are
//! served here from a per-thread free list of 64-byte cells: after the first cycles every
//! request is a pointer pop, with no lock, no system call and no page fault, and
//! [`system_allocations`] stays flat. [`allocations`] still counts every request, so the
//! reports show both.
//!
//! A binary installs it with
//! `#[global_allocator] static A: CountingAllocator = CountingAllocator;`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

static REQUESTS: AtomicU64 = AtomicU64::new(0);
static SYSTEM: AtomicU64 = AtomicU64::new(0);
/// Bytes requested and not yet freed (what a leak makes grow; RSS also counts fragmentation).
static LIVE_BYTES: AtomicU64 = AtomicU64::new(0);

/// Requests this size and alignment or smaller are served as one cell.
const CELL: Layout = match Layout::from_size_align(64, 16) {
    Ok(l) => l,
    Err(_) => panic!("valid cell layout"),
};
/// Cells a thread keeps for reuse; more are returned to the system.
const MAX_CACHED: u32 = 64;

thread_local! {
    /// This thread's requests and malloc calls (the loop measures its own thread only).
    static THREAD_REQUESTS: Cell<u64> = const { Cell::new(0) };
    static THREAD_SYSTEM: Cell<u64> = const { Cell::new(0) };
    /// Head of this thread's free list (0: empty); each free cell holds the next address.
    static FREE_HEAD: Cell<usize> = const { Cell::new(0) };
    static FREE_COUNT: Cell<u32> = const { Cell::new(0) };
}

/// `System`, counting every request, with small blocks recycled per thread.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

/// Allocation requests made in this process so far (0 unless [`CountingAllocator`] is the
/// global allocator), recycled cells included.
pub fn allocations() -> u64 {
    REQUESTS.load(Ordering::Relaxed)
}

/// Heap bytes in use now: requested and not yet freed (0 unless [`CountingAllocator`] is the
/// global allocator). A service whose `live_heap_bytes` stays flat over hours does not leak.
pub fn live_heap_bytes() -> u64 {
    LIVE_BYTES.load(Ordering::Relaxed)
}

/// Allocations that reached the system allocator (`malloc`) so far.
pub fn system_allocations() -> u64 {
    SYSTEM.load(Ordering::Relaxed)
}

#[inline]
fn note_request() {
    REQUESTS.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD_REQUESTS.try_with(|n| n.set(n.get() + 1));
}

#[inline]
fn note_system() {
    SYSTEM.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD_SYSTEM.try_with(|n| n.set(n.get() + 1));
}

fn is_small(layout: Layout) -> bool {
    layout.size() <= CELL.size() && layout.align() <= CELL.align()
}

fn pop_cell() -> Option<*mut u8> {
    // `try_with`: during thread teardown the list is gone; fall back to the system then.
    FREE_HEAD
        .try_with(|head| {
            let cell = head.get();
            if cell == 0 {
                return None;
            }
            // SAFETY: `cell` was pushed by `push_cell` on this thread: a live CELL-sized block
            // whose first word holds the next free address.
            let next = unsafe { (cell as *const usize).read() };
            head.set(next);
            let _ = FREE_COUNT.try_with(|n| n.set(n.get() - 1));
            Some(cell as *mut u8)
        })
        .ok()
        .flatten()
}

fn push_cell(ptr: *mut u8) -> bool {
    FREE_HEAD
        .try_with(|head| {
            let full = FREE_COUNT
                .try_with(|n| n.get() >= MAX_CACHED)
                .unwrap_or(true);
            if full {
                return false;
            }
            // SAFETY: `ptr` is a CELL-sized, CELL-aligned block the caller no longer uses, so
            // its first word may hold the list link.
            unsafe { (ptr as *mut usize).write(head.get()) };
            head.set(ptr as usize);
            let _ = FREE_COUNT.try_with(|n| n.set(n.get() + 1));
            true
        })
        .unwrap_or(false)
}

// SAFETY: large requests go to `System` unchanged. Small ones (≤ 64 bytes, align ≤ 16) are
// always backed by a `System` block of layout CELL, handed out to one owner at a time (popped
// from or pushed to a per-thread list only), and returned to `System` with that same layout, so
// every block is valid for the layout it was requested with and is freed exactly once.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_request();
        LIVE_BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        if is_small(layout) {
            if let Some(cell) = pop_cell() {
                return cell;
            }
            note_system();
            // SAFETY: CELL has a non-zero size.
            return unsafe { System.alloc(CELL) };
        }
        note_system();
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which is `System.alloc`'s.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as u64, Ordering::Relaxed);
        if is_small(layout) {
            if !push_cell(ptr) {
                // SAFETY: small blocks are CELL blocks from `System` (see `alloc`).
                unsafe { System.dealloc(ptr, CELL) };
            }
            return;
        }
        // SAFETY: `ptr` came from `System` with `layout`, as the caller guarantees.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: the caller guarantees `new_size` with `layout.align()` forms a valid layout.
        let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        if !is_small(layout) && !is_small(new_layout) {
            note_request();
            note_system();
            LIVE_BYTES.fetch_add(new_size as u64, Ordering::Relaxed);
            LIVE_BYTES.fetch_sub(layout.size() as u64, Ordering::Relaxed);
            // SAFETY: `ptr` came from `System` with `layout` (not small), and `new_size` is
            // valid as the caller guarantees.
            return unsafe { System.realloc(ptr, layout, new_size) };
        }
        // Crossing the cell boundary (or staying small): move the bytes ourselves.
        // SAFETY: `new_layout` is valid and non-zero-sized per the caller's contract.
        let new = unsafe { self.alloc(new_layout) };
        if !new.is_null() {
            // SAFETY: both blocks are valid for min(old, new) bytes and do not overlap; the old
            // block is freed once, with the layout it was allocated with.
            unsafe {
                std::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                self.dealloc(ptr, layout);
            }
        }
        new
    }
}

/// Both counters of the calling thread at one instant; subtract two to get what a stretch of
/// this thread's code did (other threads, such as the controller's swap-request worker, are
/// not counted).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct AllocationCounts {
    /// Requests, recycled cells included.
    pub requests: u64,
    /// Requests that reached `malloc`.
    pub system: u64,
}

impl AllocationCounts {
    /// This thread's counters now.
    pub fn now() -> Self {
        Self {
            requests: THREAD_REQUESTS.try_with(Cell::get).unwrap_or(0),
            system: THREAD_SYSTEM.try_with(Cell::get).unwrap_or(0),
        }
    }

    /// What happened since `self` was taken.
    pub fn elapsed(self) -> Self {
        let now = Self::now();
        Self {
            requests: now.requests - self.requests,
            system: now.system - self.system,
        }
    }
}
