//! The counting allocator: every request is counted on its thread and in the process, live
//! bytes go back to where they were once the blocks are freed, and memory handed out is usable.

use torqueloop_rt::{live_heap_bytes, AllocationCounts, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn every_request_of_this_thread_is_counted_and_none_of_other_threads() {
    // This thread's counter: the harness runs other tests on other threads meanwhile.
    let mark = AllocationCounts::now();
    for i in 0..1000u64 {
        let b = std::hint::black_box(Box::new([i; 6]));
        assert_eq!(b[5], i);
    }
    let mut v: Vec<u8> = Vec::with_capacity(1);
    v.extend_from_slice(&[1; 100]); // a realloc is a request too
    let spent = mark.elapsed();
    assert!(
        (1002..1010).contains(&spent.requests),
        "each Box, the Vec and its growth: {spent:?}"
    );
    let idle = AllocationCounts::now();
    let other = std::thread::spawn(|| {
        let mark = AllocationCounts::now();
        for i in 0..1000u64 {
            drop(std::hint::black_box(Box::new(i)));
        }
        mark.elapsed().requests
    });
    assert!(
        other.join().unwrap() >= 1000,
        "the other thread counts its own"
    );
    let here = idle.elapsed().requests;
    assert!(
        here < 100,
        "spawning and joining allocates a little here, the other thread's 1000 are not counted: {here}"
    );
}

#[test]
fn freed_blocks_leave_the_live_byte_count() {
    let before = live_heap_bytes();
    let big = std::hint::black_box(vec![7u64; 1 << 20]); // 8 MiB: far above other tests' noise
    let during = live_heap_bytes();
    assert!(
        during >= before + (8 << 20) - (1 << 20),
        "live bytes grew by the block: {before} → {during}"
    );
    assert_eq!(big.iter().sum::<u64>(), 7 << 20);
    drop(big);
    let after = live_heap_bytes();
    assert!(
        after < during - (7 << 20),
        "live bytes fell back after the free: {during} → {after}"
    );
}

#[test]
fn memory_handed_out_holds_its_data_across_reallocs() {
    let mut v: Vec<u8> = Vec::with_capacity(8);
    for i in 0..5000u32 {
        v.push((i % 251) as u8);
    }
    assert!(v.iter().enumerate().all(|(i, &x)| x == (i % 251) as u8));
    v.truncate(10);
    v.shrink_to_fit();
    assert_eq!(v, (0..10u8).collect::<Vec<_>>());
    let zeroed = vec![0u64; 10_000];
    assert!(zeroed.iter().all(|&x| x == 0));
}
