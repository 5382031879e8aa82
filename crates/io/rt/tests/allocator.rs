//! The counting allocator: every request is counted, small blocks are recycled per thread, and
//! memory handed out is usable and distinct.

use torqueloop_rt::{AllocationCounts, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn small_blocks_are_recycled_without_reaching_the_system() {
    // Warm the thread's free list.
    for _ in 0..4 {
        drop(std::hint::black_box(Box::new([0u64; 4])));
    }
    // This thread's counters: the harness runs other tests on other threads meanwhile.
    let mark = AllocationCounts::now();
    for i in 0..1000u64 {
        let b = std::hint::black_box(Box::new([i; 6])); // 48 bytes, like iceoryx2's Rc
        assert_eq!(b[5], i);
    }
    let spent = mark.elapsed();
    assert!(
        spent.requests >= 1000,
        "every request is counted: {spent:?}"
    );
    assert_eq!(spent.system, 0, "recycled cells never reach malloc");
}

#[test]
fn live_small_blocks_are_distinct_and_hold_their_data() {
    let blocks: Vec<Box<[u8; 40]>> = (0..200u8).map(|i| Box::new([i; 40])).collect();
    for (i, b) in blocks.iter().enumerate() {
        assert!(b.iter().all(|&x| x == i as u8), "block {i} was overwritten");
    }
    let mut addrs: Vec<usize> = blocks.iter().map(|b| b.as_ptr() as usize).collect();
    addrs.sort_unstable();
    addrs.dedup();
    assert_eq!(addrs.len(), 200);
}

#[test]
fn realloc_across_the_cell_boundary_keeps_the_bytes() {
    let mut v: Vec<u8> = Vec::with_capacity(8);
    for i in 0..5000u32 {
        v.push((i % 251) as u8);
    }
    assert!(v.iter().enumerate().all(|(i, &x)| x == (i % 251) as u8));
    v.truncate(10);
    v.shrink_to_fit();
    assert_eq!(v, (0..10u8).collect::<Vec<_>>());
    let big = vec![7u64; 10_000];
    assert_eq!(big.iter().sum::<u64>(), 70_000);
}

#[test]
fn other_threads_keep_their_own_lists() {
    let handles: Vec<_> = (0..4u64)
        .map(|t| {
            std::thread::spawn(move || {
                let mut sum = 0u64;
                for i in 0..10_000u64 {
                    let b = std::hint::black_box(Box::new([t * i; 3]));
                    sum = sum.wrapping_add(b[2]);
                }
                sum
            })
        })
        .collect();
    for (t, h) in handles.into_iter().enumerate() {
        let expect = (0..10_000u64).fold(0u64, |s, i| s.wrapping_add(t as u64 * i));
        assert_eq!(h.join().unwrap(), expect);
    }
}
