//! The hard path allocates nothing: `PlantCore::sample → ControllerCore::step →
//! PlantCore::apply` over 1,000 cycles, for every one of the seven laws, counted by a global
//! allocator.
//!
//! The allocator counts only on a thread that has switched counting on (a thread-local flag),
//! so the test harness's other threads, and this thread's own set-up and assertions, are not
//! counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use torqueloop_config::Config;
use torqueloop_control::Variant;
use torqueloop_cycle::{ControllerCore, PlantCore, Rig};

/// `System`, counting every allocation (alloc, alloc_zeroed, realloc) made while the calling
/// thread has counting enabled.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

impl Counting {
    #[inline]
    fn note() {
        // `try_with`: during TLS teardown the flag is gone, and nothing is being counted then.
        // The flag is a const-initialised `Cell<bool>` with no destructor, so reading it never
        // allocates (no recursion into the allocator).
        if COUNTING.try_with(Cell::get).unwrap_or(false) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
    }
}

// SAFETY: every method forwards its arguments unchanged to `System`, which upholds the
// `GlobalAlloc` contract; the counting around it neither allocates nor touches the memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        Self::note();
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract (non-zero size), which is
        // exactly `System.alloc`'s.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        Self::note();
        // SAFETY: as for `alloc`: the caller's contract is `System.alloc_zeroed`'s.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        Self::note();
        // SAFETY: `ptr` was allocated by this allocator, i.e. by `System`, with `layout`, and
        // the caller guarantees `new_size` is valid, as `System.realloc` requires.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by this allocator, i.e. by `System`, with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` with this thread's allocations counted; returns how many it made.
fn allocations_in(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

/// The paper config of `variant`, with the exact forms taken from their adaptive twin's file.
fn config(variant: Variant) -> Config {
    let (file, overrides) = match variant {
        Variant::Spsd | Variant::Spd | Variant::Spdhc | Variant::De99 => {
            (format!("paper-{}.toml", variant.id()), vec![])
        }
        Variant::SpsdExact => ("paper-spsd.toml".into(), vec![variant]),
        Variant::SpdExact => ("paper-spd.toml".into(), vec![variant]),
        Variant::SpdhcExact => ("paper-spdhc.toml".into(), vec![variant]),
    };
    let overrides: Vec<String> = overrides
        .into_iter()
        .map(|v| format!("controller.variant={}", v.id()))
        .collect();
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../configs")).join(file);
    Config::load(&path, &overrides).unwrap_or_else(|e| panic!("{variant}: {e}"))
}

#[test]
fn the_hard_path_allocates_nothing() {
    // The counter works (so a zero below means something).
    let counted = allocations_in(|| drop(std::hint::black_box(Box::new(0u64))));
    assert_eq!(counted, 1, "the counting allocator does not count");

    for variant in Variant::ALL {
        let cfg = config(variant);
        let rig = Rig::of(&cfg).unwrap();
        let mut plant = PlantCore::new(&cfg, &rig);
        let mut controller =
            ControllerCore::new(&cfg, &rig).unwrap_or_else(|e| panic!("{variant}: {e}"));
        assert_eq!(controller.law().variant(), variant);

        // Warm-up: one cycle outside the count.
        let m = plant.sample();
        let step = controller.step(0, &m);
        plant.apply(&step.u);

        let n = allocations_in(|| {
            for seq in 1..=1_000 {
                let m = plant.sample();
                let step = controller.step(seq, std::hint::black_box(&m));
                std::hint::black_box(plant.apply(&step.u));
            }
        });
        assert_eq!(
            n, 0,
            "{variant}: {n} allocation(s) in 1,000 cycles of sample → step → apply"
        );
    }
}
