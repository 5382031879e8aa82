//! Tests through the public API only. No upper latency bounds: CI machines are noisy.

use crate::{
    apply, monotonic_ns, set_timer_slack_ns, sleep_until_ns, spin_until_ns, PeriodicClock,
    RtRequest, Shutdown,
};

const MS: u64 = 1_000_000;

#[test]
fn monotonic_ns_increases() {
    let a = monotonic_ns();
    std::thread::sleep(std::time::Duration::from_millis(1));
    let b = monotonic_ns();
    assert!(b > a, "{b} <= {a}");
    assert!(b - a >= MS);
}

#[test]
fn sleep_and_spin_reach_their_deadline() {
    let t = monotonic_ns() + 2 * MS;
    sleep_until_ns(t);
    assert!(monotonic_ns() >= t);
    let t = monotonic_ns() + 200_000;
    spin_until_ns(t);
    assert!(monotonic_ns() >= t);
    // Deadlines in the past return at once.
    sleep_until_ns(0);
    spin_until_ns(0);
}

/// 50 ticks: ideal ticks sit exactly on the `start + index * period` grid, one period apart
/// (or `1 + overruns` periods when a wake-up was late enough to skip), and never early.
fn run_ticks(spin_margin_ns: u64) {
    let start = monotonic_ns() + MS;
    let mut clock = PeriodicClock::new(MS, start, spin_margin_ns);
    assert_eq!(clock.period_ns(), MS);
    assert_eq!(clock.next_tick_ns(), start);
    let mut previous: Option<crate::Tick> = None;
    for _ in 0..50 {
        let tick = clock.wait_next();
        assert!(tick.actual_ns >= tick.ideal_ns, "{tick:?}");
        assert_eq!(tick.ideal_ns, start + tick.index * MS, "{tick:?}");
        match previous {
            None => assert_eq!((tick.ideal_ns, tick.index), (start, 0)),
            Some(prev) => {
                let periods = 1 + prev.overruns;
                assert_eq!(
                    tick.ideal_ns - prev.ideal_ns,
                    periods * MS,
                    "{prev:?} -> {tick:?}"
                );
                assert_eq!(tick.index - prev.index, periods);
            }
        }
        assert_eq!(
            clock.next_tick_ns(),
            tick.ideal_ns + (1 + tick.overruns) * MS
        );
        previous = Some(tick);
    }
}

#[test]
fn periodic_clock_sleeping() {
    run_ticks(0);
}

#[test]
fn periodic_clock_with_spin_margin() {
    run_ticks(100_000);
}

#[test]
fn periodic_clock_skips_overruns_instead_of_bursting() {
    let period = 20 * MS;
    let start = monotonic_ns();
    let mut clock = PeriodicClock::new(period, start, 0);
    std::thread::sleep(std::time::Duration::from_nanos(5 * period));
    let tick = clock.wait_next();
    assert_eq!(tick.ideal_ns, start);
    assert_eq!(tick.index, 0);
    assert!(tick.overruns >= 4, "{tick:?}");
    assert!(tick.latency_ns() >= 5 * period, "{tick:?}");
    // The next tick is on the grid and after the wake-up: no burst of catch-up ticks.
    let next = clock.next_tick_ns();
    assert_eq!(next, start + (1 + tick.overruns) * period);
    assert!(next > tick.actual_ns, "{next} <= {tick:?}");
    assert!(next > monotonic_ns());
    let tick2 = clock.wait_next();
    assert_eq!(tick2.ideal_ns, next);
    assert_eq!(tick2.index, 1 + tick.overruns);
}

#[test]
#[should_panic]
fn periodic_clock_rejects_zero_period() {
    let _ = PeriodicClock::new(0, 0, 0);
}

#[test]
fn apply_refuses_impossible_core() {
    let outcome = apply(&RtRequest {
        core: Some(10_000),
        ..RtRequest::default()
    });
    assert_eq!(outcome.items.len(), 1);
    let item = outcome.item("pin").expect("pin item");
    assert!(!item.granted);
    assert!(item.detail.contains("10000"), "{}", item.detail);
    assert!(!outcome.all_granted());
    let text = outcome.to_string();
    assert!(
        text.starts_with("pinned to core 10000: refused: "),
        "{text}"
    );
    assert!(text.contains("available cores"), "{text}");
}

#[test]
fn apply_refuses_out_of_range_priority() {
    let outcome = apply(&RtRequest {
        fifo_priority: Some(1_000),
        ..RtRequest::default()
    });
    let item = outcome.item("sched_fifo").expect("sched_fifo item");
    assert!(!item.granted);
    assert!(item.detail.contains("out of range"), "{}", item.detail);
    assert!(outcome
        .to_string()
        .starts_with("SCHED_FIFO priority 1000: refused: "));
}

#[test]
fn apply_default_requests_nothing() {
    let outcome = apply(&RtRequest::default());
    assert!(outcome.items.is_empty());
    assert!(outcome.all_granted());
    assert_eq!(outcome.to_string(), "no real-time settings requested");
}

#[test]
fn apply_prefaults_stack_or_refuses_cleanly() {
    // Fits easily in a test thread's default stack.
    let outcome = apply(&RtRequest {
        prefault_stack_bytes: 256 * 1024,
        ..RtRequest::default()
    });
    assert!(outcome.all_granted(), "{outcome}");
    assert_eq!(
        outcome.to_string(),
        "prefault 262144 bytes of stack: granted"
    );
    // Far more than any thread's stack: refused, not a stack overflow.
    let outcome = apply(&RtRequest {
        prefault_stack_bytes: 1 << 40,
        ..RtRequest::default()
    });
    let item = outcome.item("prefault_stack").expect("prefault item");
    assert!(!item.granted, "{outcome}");
}

#[test]
fn timer_slack_can_be_set() {
    // Timer slack is per thread, so this only affects this test's thread.
    set_timer_slack_ns(1_000).expect("prctl(PR_SET_TIMERSLACK)");
}

#[test]
fn shutdown_request_sets_flag_for_all_clones() {
    let shutdown = Shutdown::install().expect("install signal handlers");
    let clone = shutdown.clone();
    assert!(!shutdown.requested());
    clone.request();
    assert!(shutdown.requested());
    assert!(clone.requested());
}
