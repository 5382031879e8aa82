//! `CLOCK_MONOTONIC` time, absolute sleeps and the periodic loop clock.

use std::hint::spin_loop;

const NS_PER_SEC: u64 = 1_000_000_000;

/// Nanoseconds on `CLOCK_MONOTONIC` (since an arbitrary point, typically boot).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec and CLOCK_MONOTONIC is always supported on
    // Linux, so clock_gettime only writes into `ts`.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    ts.tv_sec as u64 * NS_PER_SEC + ts.tv_nsec as u64
}

/// Sleeps until `CLOCK_MONOTONIC` reads at least `t` ns, with `clock_nanosleep(TIMER_ABSTIME)`.
///
/// Returns at once if `t` is already past. Signals (`EINTR`) do not cut the sleep short.
pub fn sleep_until_ns(t: u64) {
    let ts = libc::timespec {
        tv_sec: (t / NS_PER_SEC) as libc::time_t,
        tv_nsec: (t % NS_PER_SEC) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec that outlives the call; with TIMER_ABSTIME the
        // remaining-time pointer is unused, so passing null is allowed.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        // clock_nanosleep returns the error number itself; only EINTR is worth a retry.
        if rc != libc::EINTR {
            break;
        }
    }
}

/// Busy-waits (with [`std::hint::spin_loop`]) until `CLOCK_MONOTONIC` reads at least `t` ns.
pub fn spin_until_ns(t: u64) {
    while monotonic_ns() < t {
        spin_loop();
    }
}

/// One tick of a [`PeriodicClock`], as returned by [`PeriodicClock::wait_next`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The deadline that was waited for, ns on `CLOCK_MONOTONIC`.
    pub ideal_ns: u64,
    /// When the wait actually returned, ns on `CLOCK_MONOTONIC` (`>= ideal_ns`).
    pub actual_ns: u64,
    /// Number of this tick: `(ideal_ns - start_ns) / period_ns`. Jumps by `1 + overruns`.
    pub index: u64,
    /// Ticks skipped after this one because the wake-up was that many whole periods late.
    pub overruns: u64,
}

impl Tick {
    /// How late the wake-up was, `actual_ns - ideal_ns`.
    pub fn latency_ns(&self) -> u64 {
        self.actual_ns.saturating_sub(self.ideal_ns)
    }
}

/// Absolute periodic clock on `CLOCK_MONOTONIC`: tick `k` is due at `start_ns + k * period_ns`,
/// so jitter in one cycle never drifts the following ones.
#[derive(Debug, Clone)]
pub struct PeriodicClock {
    period_ns: u64,
    next_tick_ns: u64,
    spin_margin_ns: u64,
    next_index: u64,
}

impl PeriodicClock {
    /// A clock whose first tick is due at `start_ns`, then every `period_ns`.
    ///
    /// Each wait sleeps until `spin_margin_ns` before the tick and busy-spins the rest
    /// (0 = pure sleep).
    ///
    /// # Panics
    ///
    /// If `period_ns` is 0.
    pub fn new(period_ns: u64, start_ns: u64, spin_margin_ns: u64) -> Self {
        assert!(period_ns > 0, "PeriodicClock period must be > 0 ns");
        Self {
            period_ns,
            next_tick_ns: start_ns,
            spin_margin_ns,
            next_index: 0,
        }
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// When the next tick is due, ns on `CLOCK_MONOTONIC`.
    pub fn next_tick_ns(&self) -> u64 {
        self.next_tick_ns
    }

    /// Waits for the next tick, then advances the clock by one period.
    ///
    /// If the wake-up is one or more whole periods late, the missed ticks are not replayed as a
    /// burst: the clock skips to the first tick after the wake-up and reports how many it
    /// skipped in [`Tick::overruns`]. Does not allocate.
    pub fn wait_next(&mut self) -> Tick {
        let ideal_ns = self.next_tick_ns;
        if self.spin_margin_ns > 0 {
            sleep_until_ns(ideal_ns.saturating_sub(self.spin_margin_ns));
            while monotonic_ns() < ideal_ns {
                std::hint::spin_loop();
            }
        } else {
            sleep_until_ns(ideal_ns);
        }
        let actual_ns = monotonic_ns().max(ideal_ns);
        let overruns = (actual_ns - ideal_ns) / self.period_ns;
        let tick = Tick {
            ideal_ns,
            actual_ns,
            index: self.next_index,
            overruns,
        };
        self.next_tick_ns = ideal_ns + (overruns + 1) * self.period_ns;
        self.next_index += overruns + 1;
        tick
    }
}

/// The plant's clock as a type: when cycle k starts, and until when its command may come.
#[derive(Debug, Clone)]
pub enum CycleClock {
    /// Simulated time (`plant.mode = "lockstep"`): cycle k is at k · period, at once; its
    /// command may take `timeout_ns` from the sample (`ipc.lockstep_timeout_s`).
    Lockstep {
        /// The period, ns.
        period_ns: u64,
        /// How long a command may take, ns.
        timeout_ns: u64,
    },
    /// CLOCK_MONOTONIC: cycle k starts at its tick; its command must come by the tick plus
    /// `deadline_ns` (`plant.deadline_fraction` · period).
    Realtime {
        /// The tick source.
        clock: PeriodicClock,
        /// How long after the tick a command may come, ns.
        deadline_ns: u64,
    },
}

/// The start of one cycle, as [`CycleClock`]'s `LoopClock::start` gives it (on CLOCK_MONOTONIC).
pub use torqueloop_ports::CycleStart;

impl torqueloop_ports::LoopClock for CycleClock {
    /// Whether time is simulated.
    fn is_lockstep(&self) -> bool {
        matches!(self, Self::Lockstep { .. })
    }

    /// Starts cycle `seq`: at once in lockstep, at its tick in realtime (sleeping and spinning
    /// as the [`PeriodicClock`] does). Allocates nothing.
    #[inline]
    fn start(&mut self, seq: u64) -> CycleStart {
        match self {
            Self::Lockstep { period_ns, .. } => CycleStart {
                ideal_ns: seq * *period_ns,
                actual_ns: monotonic_ns(),
                overruns: 0,
            },
            Self::Realtime { clock, .. } => {
                let tick = clock.wait_next();
                CycleStart {
                    ideal_ns: tick.ideal_ns,
                    actual_ns: tick.actual_ns,
                    overruns: tick.overruns,
                }
            }
        }
    }

    /// Until when (CLOCK_MONOTONIC) the plant waits for the command of the cycle that
    /// `started` and whose sample went out at `publish_ns`.
    #[inline]
    fn command_deadline(&self, started: &CycleStart, publish_ns: u64) -> u64 {
        match self {
            Self::Lockstep { timeout_ns, .. } => publish_ns + timeout_ns,
            Self::Realtime { deadline_ns, .. } => started.ideal_ns + deadline_ns,
        }
    }

    /// CLOCK_MONOTONIC, in either kind (a lockstep run's stamps are real too).
    #[inline]
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
}

/// One step of a polling wait that shares the CPU: a `spin_loop` hint, and every 64th call a
/// `sched_yield`, so two processes polling on a 2-core host still both make progress.
/// `spins` is the caller's counter.
#[inline]
pub fn relax(spins: &mut u32) {
    *spins = spins.wrapping_add(1);
    if *spins % 64 == 0 {
        std::thread::yield_now();
    } else {
        std::hint::spin_loop();
    }
}
