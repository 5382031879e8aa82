//! Helper threads with one owner.
//!
//! Each process declares its helper threads (recorder, handover, status, swap requests, …) on
//! one [`Helpers`]: it spawns them by name before the hard thread takes its core and
//! SCHED_FIFO (so they inherit neither), moves each off the loop's cores, gives them one stop
//! request, and stops and joins them within a bound on every exit path — an early return on
//! an error included, because dropping the owner stops them. A helper that cannot start stops
//! every other helper, and its reason is the error.

use std::fmt::Display;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long the owner waits, in all, for its helpers to end once told to stop.
pub const STOP_BOUND: Duration = Duration::from_secs(2);

/// The one stop request of an owner's helpers.
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// Whether the helpers were told to stop.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Tells every helper of the owner to stop.
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// The flag itself, for a helper that keeps an `Arc<AtomicBool>`.
    pub fn shared(&self) -> Arc<AtomicBool> {
        self.0.clone()
    }
}

/// What a helper returns, once it has ended.
#[derive(Debug)]
pub struct Outcome<T>(mpsc::Receiver<T>);

impl<T> Outcome<T> {
    /// The helper's return value once it ends, however long that takes: for a helper whose
    /// result is the product (a recorder finishing its files). `None` if it panicked.
    pub fn join(self) -> Option<T> {
        self.0.recv().ok()
    }

    /// The helper's return value, waiting at most `bound` for it; `None` if it has not ended
    /// by then (or panicked).
    pub fn wait(&self, bound: Duration) -> Option<T> {
        self.0.recv_timeout(bound).ok()
    }
}

/// A helper's word that it started (or why it could not).
#[derive(Debug)]
pub struct Started(mpsc::SyncSender<Result<(), String>>);

impl Started {
    /// It is up.
    pub fn ok(self) {
        let _ = self.0.send(Ok(()));
    }

    /// It could not start, because of `why`.
    pub fn failed(self, why: impl Display) {
        let _ = self.0.send(Err(why.to_string()));
    }
}

/// Why a helper could not start (the process, the helper and the reason).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HelperError(pub String);

impl Display for HelperError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for HelperError {}

struct Running {
    name: String,
    thread: JoinHandle<()>,
}

/// The helper threads of one process (see the module's documentation).
pub struct Helpers {
    process: String,
    loop_cores: Vec<i64>,
    stop: StopFlag,
    running: Vec<Running>,
    bound: Duration,
}

impl Helpers {
    /// The helpers of `process` (its name in messages), kept off `loop_cores` (the configured
    /// `rt.*_core`; negative: not pinned).
    pub fn new(process: &str, loop_cores: &[i64]) -> Self {
        Self {
            process: process.to_owned(),
            loop_cores: loop_cores.to_vec(),
            stop: StopFlag::default(),
            running: Vec::new(),
            bound: STOP_BOUND,
        }
    }

    /// Waits at most `bound` in all for the helpers to end once told to stop.
    pub fn with_bound(mut self, bound: Duration) -> Self {
        self.bound = bound;
        self
    }

    /// The stop request the helpers share.
    pub fn stop_flag(&self) -> StopFlag {
        self.stop.clone()
    }

    /// The names of the helpers spawned so far, in order.
    pub fn names(&self) -> Vec<&str> {
        self.running.iter().map(|r| r.name.as_str()).collect()
    }

    /// Spawns helper `name`, running `body(stop)` off the loop's cores; its return value comes
    /// back through the [`Outcome`]. If the thread cannot be made, every other helper is
    /// stopped and the error says which.
    pub fn spawn<T: Send + 'static>(
        &mut self,
        name: &str,
        body: impl FnOnce(StopFlag) -> T + Send + 'static,
    ) -> Result<Outcome<T>, HelperError> {
        let (tx, rx) = mpsc::sync_channel(1);
        let stop = self.stop.clone();
        let cores = self.loop_cores.clone();
        let who = format!("{}: the {name} thread", self.process);
        let spawned = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                if let Err(e) = crate::host::keep_off(&cores) {
                    crate::say!("{who} cannot keep off the loop's cores {cores:?} ({e}); it runs where it may");
                }
                let _ = tx.send(body(stop));
            });
        match spawned {
            Ok(thread) => {
                self.running.push(Running {
                    name: name.to_owned(),
                    thread,
                });
                Ok(Outcome(rx))
            }
            Err(e) => {
                self.stop_all();
                Err(HelperError(format!(
                    "{}: cannot start its {name} thread: {e}",
                    self.process
                )))
            }
        }
    }

    /// Spawns helper `name`, which must say whether it started (`body(stop, started)`), and
    /// waits for its word. One that cannot start stops every other helper; its reason is the
    /// error.
    pub fn spawn_started<T: Send + 'static>(
        &mut self,
        name: &str,
        body: impl FnOnce(StopFlag, Started) -> T + Send + 'static,
    ) -> Result<Outcome<T>, HelperError> {
        let (said, word) = mpsc::sync_channel(1);
        let outcome = self.spawn(name, move |stop| body(stop, Started(said)))?;
        let why = match word.recv() {
            Ok(Ok(())) => return Ok(outcome),
            Ok(Err(why)) => why,
            Err(_) => "it ended before it said it had started".to_owned(),
        };
        self.stop_all();
        Err(HelperError(format!(
            "{}: its {name} thread could not start: {why}",
            self.process
        )))
    }

    /// Tells every helper to stop and joins them, waiting at most the bound in all. Returns
    /// the names of those still running after it (left to end by themselves, and said).
    pub fn stop_all(&mut self) -> Vec<String> {
        self.stop.request();
        let until = Instant::now() + self.bound;
        let mut late = Vec::new();
        for r in self.running.drain(..) {
            while !r.thread.is_finished() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(2));
            }
            if r.thread.is_finished() {
                let _ = r.thread.join();
            } else {
                late.push(r.name);
            }
        }
        if !late.is_empty() {
            crate::say!(
                "{}: helper thread(s) {} did not stop within {:?}; leaving them",
                self.process,
                late.join(", "),
                self.bound
            );
        }
        late
    }
}

impl Drop for Helpers {
    fn drop(&mut self) {
        self.stop_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    /// A helper that runs until told to stop, counting itself out in `ended`.
    fn until_stopped(ended: &Arc<AtomicUsize>) -> impl FnOnce(StopFlag) -> u32 + Send + 'static {
        let ended = ended.clone();
        move |stop| {
            while !stop.requested() {
                std::thread::sleep(Duration::from_millis(1));
            }
            ended.fetch_add(1, Ordering::SeqCst);
            7
        }
    }

    #[test]
    fn a_helper_that_cannot_start_stops_every_other_and_says_why() {
        let ended = Arc::new(AtomicUsize::new(0));
        let mut helpers = Helpers::new("test", &[]);
        let first = helpers.spawn("first", until_stopped(&ended)).unwrap();
        helpers.spawn("second", until_stopped(&ended)).unwrap();
        let e = helpers
            .spawn_started("ports", |_stop, started| started.failed("no port left"))
            .unwrap_err()
            .to_string();
        assert_eq!(e, "test: its ports thread could not start: no port left");
        assert_eq!(ended.load(Ordering::SeqCst), 2, "both others stopped");
        assert_eq!(first.wait(Duration::ZERO), Some(7), "and were joined");
        // One that ends without a word is refused too.
        let mut helpers = Helpers::new("test", &[]);
        let e = helpers
            .spawn_started("mute", |_stop, started| drop(started))
            .unwrap_err()
            .to_string();
        assert!(e.contains("ended before it said it had started"), "{e}");
    }

    #[test]
    fn an_early_return_stops_and_joins_the_helpers() {
        let ended = Arc::new(AtomicUsize::new(0));
        let fails = |ended: &Arc<AtomicUsize>| -> Result<(), HelperError> {
            let mut helpers = Helpers::new("test", &[]);
            helpers.spawn("worker", until_stopped(ended))?;
            helpers.spawn_started("status", |stop, started| {
                started.ok();
                while !stop.requested() {
                    std::thread::sleep(Duration::from_millis(1));
                }
            })?;
            Err(HelperError("the plant is gone".into()))
        };
        assert!(fails(&ended).is_err());
        assert_eq!(
            ended.load(Ordering::SeqCst),
            1,
            "dropped on the error path: stopped"
        );
    }

    #[test]
    fn a_helper_that_ignores_the_stop_is_left_after_the_bound_not_waited_for() {
        let mut helpers = Helpers::new("test", &[]).with_bound(Duration::from_millis(50));
        let (release, hold) = mpsc::channel::<()>();
        helpers
            .spawn("stubborn", move |_stop| {
                let _ = hold.recv();
            })
            .unwrap();
        let started = Instant::now();
        assert_eq!(helpers.stop_all(), ["stubborn"]);
        assert!(started.elapsed() < Duration::from_secs(5));
        drop(release);
    }

    /// The cores the calling thread may run on.
    fn allowed_cores() -> Vec<usize> {
        // SAFETY: an all-zero cpu_set_t is a valid (empty) set.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        // SAFETY: `set` is a valid, exclusively borrowed cpu_set_t of the size passed; 0 is
        // the calling thread.
        let rc = unsafe { libc::sched_getaffinity(0, std::mem::size_of_val(&set), &mut set) };
        assert_eq!(rc, 0, "sched_getaffinity");
        (0..libc::CPU_SETSIZE as usize)
            // SAFETY: `c` is below CPU_SETSIZE and `set` is initialised.
            .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
            .collect()
    }

    #[test]
    fn helpers_run_off_the_loop_cores() {
        let cores = std::thread::available_parallelism().map_or(1, usize::from);
        if cores < 2 {
            eprintln!("one core: nothing to keep off");
            return;
        }
        let mut helpers = Helpers::new("test", &[0]);
        let affinity = helpers.spawn("probe", |_stop| allowed_cores()).unwrap();
        let allowed = affinity.wait(Duration::from_secs(5)).unwrap();
        assert!(!allowed.contains(&0), "{allowed:?}");
        assert!(!allowed.is_empty());
    }
}
