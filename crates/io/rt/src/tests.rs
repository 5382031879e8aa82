//! Tests through the public API only. No upper latency bounds: CI machines are noisy.

use crate::LoopClock as _;
use crate::{
    apply, monotonic_ns, set_timer_slack_ns, sleep_until_ns, spin_until_ns, CycleClock,
    PeriodicClock, RtRequest, Shutdown,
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

#[test]
fn take_clears_the_shutdown_flag() {
    let s = Shutdown::default();
    assert!(!s.take());
    s.request();
    assert!(s.requested());
    assert!(s.take());
    assert!(!s.requested());
    assert!(!s.take());
}

fn lock_dir(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("torqueloop-rt-lock-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn an_instance_lock_is_exclusive_names_its_holder_and_is_released_on_drop() {
    use crate::process::{InstanceLock, LockError};
    use std::os::unix::fs::PermissionsExt;
    let dir = lock_dir("excl");
    let first = InstanceLock::acquire_in(&dir, "inst").unwrap();
    let mode = std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o700, "the lock directory is owner-only");
    match InstanceLock::acquire_in(&dir, "inst") {
        Err(LockError::Held { path, pid }) => {
            assert_eq!(path, first.path());
            assert_eq!(pid, Some(std::process::id()));
        }
        other => panic!("second lock: {other:?}"),
    }
    // Another instance is independent.
    let other = InstanceLock::acquire_in(&dir, "other").unwrap();
    drop(first);
    let again = InstanceLock::acquire_in(&dir, "inst").unwrap();
    drop((again, other));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_instance_lock_refuses_a_directory_others_can_write() {
    use crate::process::{InstanceLock, LockError};
    use std::os::unix::fs::PermissionsExt;
    let dir = lock_dir("open");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
    match InstanceLock::acquire_in(&dir, "inst") {
        Err(e @ LockError::UnsafeDirectory { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("writable by others (mode 777)"), "{msg}");
            assert!(msg.contains("remove it"), "{msg}");
        }
        other => panic!("lock in a 0777 directory: {other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_child_that_dies_with_its_parent_gets_sigterm_when_the_spawning_thread_ends() {
    use std::os::unix::process::ExitStatusExt;
    // PDEATHSIG fires when the spawning thread exits: a short-lived thread stands in for a
    // launcher killed with -9.
    let mut child = std::thread::spawn(|| {
        let mut cmd = std::process::Command::new("sleep");
        cmd.arg("30");
        crate::process::die_with_parent(&mut cmd).spawn().unwrap()
    })
    .join()
    .unwrap();
    let until = std::time::Instant::now() + std::time::Duration::from_secs(5);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if std::time::Instant::now() > until {
            let _ = child.kill();
            panic!("the child outlived its parent thread by 5 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    assert_eq!(status.signal(), Some(libc::SIGTERM));
}

#[test]
fn the_rt_preset_takes_the_last_two_cores_or_the_isolated_ones() {
    use crate::host::{pick_loop_cores, LoopCores};
    // A 2-core host: both cores loop, the supervisor floats.
    assert_eq!(
        pick_loop_cores(&[0, 1], &[]),
        Some(LoopCores {
            plant: 0,
            controller: 1,
            supervisor: None,
            isolated: false
        })
    );
    // Four cores, none isolated: the last two; housekeeping on core 0.
    assert_eq!(
        pick_loop_cores(&[0, 1, 2, 3], &[]),
        Some(LoopCores {
            plant: 2,
            controller: 3,
            supervisor: Some(0),
            isolated: false
        })
    );
    // Isolated 1 and 2 of 0..=3: the loop there, the supervisor on a core that is not isolated.
    assert_eq!(
        pick_loop_cores(&[0, 1, 2, 3], &[1, 2]),
        Some(LoopCores {
            plant: 1,
            controller: 2,
            supervisor: Some(0),
            isolated: true
        })
    );
    // One isolated core is not enough for two loops: the last two online ones.
    assert_eq!(
        pick_loop_cores(&[0, 1, 2], &[2]).map(|c| (c.plant, c.controller)),
        Some((1, 2))
    );
    assert_eq!(pick_loop_cores(&[0], &[]), None);
}

#[test]
fn a_lockstep_cycle_starts_at_once_at_k_periods_and_waits_its_timeout_from_the_sample() {
    let mut clock = CycleClock::Lockstep {
        period_ns: 2_500_000,
        timeout_ns: 5_000_000_000,
    };
    assert!(clock.is_lockstep());
    let before = monotonic_ns();
    let s = clock.start(7);
    assert_eq!((s.ideal_ns, s.overruns), (7 * 2_500_000, 0));
    assert!(s.actual_ns >= before, "actual is the wall clock now");
    assert_eq!(clock.command_deadline(&s, 1_000), 1_000 + 5_000_000_000);
}

#[test]
fn a_realtime_cycle_starts_at_its_tick_and_its_deadline_follows_the_tick_not_the_sample() {
    let start = monotonic_ns() + MS;
    let mut clock = CycleClock::Realtime {
        clock: PeriodicClock::new(MS, start, 0),
        deadline_ns: MS / 2,
    };
    assert!(!clock.is_lockstep());
    let first = clock.start(0);
    assert_eq!(first.ideal_ns, start);
    assert!(first.actual_ns >= start);
    assert_eq!(
        clock.command_deadline(&first, first.actual_ns + 7),
        start + MS / 2
    );
    let second = clock.start(1);
    assert_eq!(second.ideal_ns, start + (1 + first.overruns) * MS);
}
