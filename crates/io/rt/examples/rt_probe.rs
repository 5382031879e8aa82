//! Prints what real-time setup this host grants: `cargo run -p torqueloop-rt --example rt_probe`.

use torqueloop_rt::{apply, monotonic_ns, PeriodicClock, RtRequest};

fn main() {
    let worker = std::thread::Builder::new()
        .stack_size(4 << 20)
        .spawn(|| {
            let outcome = apply(&RtRequest {
                core: Some(1),
                fifo_priority: Some(80),
                lock_memory: true,
                prefault_stack_bytes: 1 << 20,
            });
            println!("{outcome}");
            let mut clock = PeriodicClock::new(1_000_000, monotonic_ns() + 1_000_000, 20_000);
            let worst = (0..1000)
                .map(|_| clock.wait_next().latency_ns())
                .max()
                .unwrap_or(0);
            println!("worst wake-up latency over 1000 x 1 ms ticks: {worst} ns");
        })
        .expect("spawn");
    worker.join().expect("join");
}
