//! systemd's service protocol for `torqueloop run` as a `Type=notify` service (the units in
//! `deploy/systemd/`): `READY=1` once the loop ticks — the first cycle record the plant
//! publishes, not when the processes were merely started — `WATCHDOG=1` only while cycle
//! records keep coming, so a loop that stalls (a hung plant, a stopped clock) stops the pets
//! and systemd's `WatchdogSec` restarts the service; `STOPPING=1` when the run ends.
//!
//! The launcher reads the records as a monitor does (a subscriber of the instance's `cycle`
//! service, off the hard path: the plant's recorder thread publishes). Nothing of this runs
//! unless `NOTIFY_SOCKET` is set.

use iceoryx2::node::Node;
use sd_notify::NotifyState;
use std::time::{Duration, Instant};
use torqueloop_proto::{ipc, CycleRecord};

/// The launcher's node name while it watches the loop for systemd.
const NODE: &str = "torqueloop-notify";

/// Without a watchdog, how often the status line is refreshed.
const STATUS_EVERY: Duration = Duration::from_secs(10);

/// The launcher's side of the protocol.
pub struct Notifier {
    instance: String,
    feed: Option<(Node<ipc::Service>, ipc::Subscriber<CycleRecord>)>,
    next_open: Instant,
    ready: bool,
    /// `WatchdogSec` as systemd passed it (`WATCHDOG_USEC`), if on.
    watchdog: Option<Duration>,
    last_pet: Option<Instant>,
    last_status: Option<Instant>,
    last_seq: Option<u64>,
    last_tick: Option<Instant>,
}

impl Notifier {
    /// A notifier when systemd asked for one (`NOTIFY_SOCKET` set), else `None`.
    pub fn from_env(instance: &str) -> Option<Self> {
        std::env::var_os("NOTIFY_SOCKET")?;
        Some(Self {
            instance: instance.to_owned(),
            feed: None,
            next_open: Instant::now(),
            ready: false,
            watchdog: sd_notify::watchdog_enabled(),
            last_pet: None,
            last_status: None,
            last_seq: None,
            last_tick: None,
        })
    }

    /// Reads the records that came since, and tells systemd what it must know. Call it often
    /// (the launcher's 5 ms watch loop).
    pub fn poll(&mut self) {
        let now = Instant::now();
        if self.feed.is_none() && now >= self.next_open {
            // The plant makes the service; until it has, try again a little later.
            self.next_open = now + Duration::from_millis(100);
            self.feed = ipc::node(&self.instance, NODE).ok().and_then(|node| {
                let service = ipc::cycle(&node, &self.instance).ok()?;
                let sub = ipc::subscriber(&service).ok()?;
                Some((node, sub))
            });
        }
        if let Some((_, sub)) = &self.feed {
            while let Ok(Some(r)) = sub.receive() {
                let seq = r.seq;
                if self.last_seq.is_none_or(|s| seq > s) {
                    self.last_seq = Some(seq);
                    self.last_tick = Some(now);
                }
            }
        }
        let Some(tick) = self.last_tick else {
            return;
        };
        let seq = self.last_seq.unwrap_or(0);
        if !self.ready {
            self.ready = true;
            let status = format!("loop running (instance {}, seq {seq})", self.instance);
            notify(&[NotifyState::Ready, NotifyState::Status(&status)]);
            self.last_status = Some(now);
        }
        if let Some(watchdog) = self.watchdog {
            // Pet twice per WatchdogSec, and only while the loop ticked within half of it.
            let half = watchdog / 2;
            let ticking = now.duration_since(tick) < half;
            let due = self
                .last_pet
                .is_none_or(|t| now.duration_since(t) >= half / 2);
            if ticking && due {
                notify(&[NotifyState::Watchdog]);
                self.last_pet = Some(now);
            }
        }
        if self
            .last_status
            .is_some_and(|t| now.duration_since(t) >= STATUS_EVERY)
        {
            let status = format!("loop running (instance {}, seq {seq})", self.instance);
            notify(&[NotifyState::Status(&status)]);
            self.last_status = Some(now);
        }
    }

    /// The run is ending: systemd is told, and the launcher's node leaves the instance.
    pub fn stopping(mut self) {
        self.feed = None;
        notify(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
    }
}

/// Sends `state`; a socket that is gone (systemd restarting) is not the run's failure.
fn notify(state: &[NotifyState]) {
    let _ = sd_notify::notify(state);
}
