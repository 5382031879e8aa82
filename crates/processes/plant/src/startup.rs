//! When the plant may start its loop: a controller writes commands, something reads the
//! samples, and (when the launcher asks, `--wait-supervisor`) a supervisor subscribes to the
//! cycle records, so that no cycle is published into the void. [`Peers::missing`] is the pure
//! rule; [`wait_for_peers`] polls the counts until it holds, a stop, or the start-up timeout,
//! whose message names what is still missing.

use crate::trust::{ForeignLog, TrustTable};
use std::sync::Mutex;
use torqueloop_config::Config;
use torqueloop_rt::{monotonic_ns, Shutdown};

/// The peers the plant counts while it waits.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Peers {
    /// Command writers (controllers) on the boards or service the plant reads.
    pub controllers: usize,
    /// Readers of the samples.
    pub sample_readers: usize,
    /// Subscribers of the cycle records.
    pub record_subscribers: usize,
}

impl Peers {
    /// What is still missing before the loop may start (`None`: nothing).
    pub fn missing(&self, wait_for_supervisor: bool) -> Option<&'static str> {
        if self.controllers == 0 {
            Some("no controller writes commands")
        } else if self.sample_readers == 0 {
            Some("nobody reads the samples")
        } else if wait_for_supervisor && self.record_subscribers == 0 {
            Some("no supervisor subscribes to the cycle records")
        } else {
            None
        }
    }
}

/// Waits until [`Peers::missing`] is satisfied by `count(trust)`, polling every 2 ms, for at
/// most `ipc.startup_timeout_s`. A bound plant (`trust`) names in its error the writers it is
/// not bound to (`foreign`).
pub fn wait_for_peers(
    cfg: &Config,
    shutdown: &Shutdown,
    wait_for_supervisor: bool,
    count: impl Fn(Option<&TrustTable>) -> Peers,
    trust: Option<&TrustTable>,
    foreign: &Mutex<ForeignLog>,
) -> anyhow::Result<()> {
    let instance = cfg.ipc.instance.as_str();
    let deadline = monotonic_ns() + cfg.timing().startup_timeout_ns;
    loop {
        let Some(missing) = count(trust).missing(wait_for_supervisor) else {
            return Ok(());
        };
        if shutdown.requested() {
            anyhow::bail!("stopped before the loop started ({missing})");
        }
        if monotonic_ns() > deadline {
            let foreign = foreign.lock().unwrap_or_else(|e| e.into_inner());
            let named: Vec<String> = foreign
                .listed
                .iter()
                .map(|w| format!("{} by {} (pid {})", w.board, w.name, w.pid))
                .collect();
            if trust.is_some() && !named.is_empty() {
                anyhow::bail!(
                    "no controller this plant is bound to connected to instance `{instance}` within {} s (ipc.startup_timeout_s); never applied, written by processes it is not bound to: {}",
                    cfg.ipc.startup_timeout_s,
                    named.join("; ")
                );
            }
            anyhow::bail!(
                "no controller connected to instance `{instance}` within {} s (ipc.startup_timeout_s; {missing}); start torqueloop-controller with the same config{}",
                cfg.ipc.startup_timeout_s,
                if trust.is_some() { " and the plant's run key (--key-file) or an expected pid" } else { "" }
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_starts_once_a_controller_and_a_reader_and_if_asked_a_supervisor_are_there() {
        let mut p = Peers::default();
        assert_eq!(p.missing(false), Some("no controller writes commands"));
        p.controllers = 1;
        assert_eq!(p.missing(false), Some("nobody reads the samples"));
        p.sample_readers = 1;
        assert_eq!(p.missing(false), None);
        assert_eq!(
            p.missing(true),
            Some("no supervisor subscribes to the cycle records")
        );
        p.record_subscribers = 1;
        assert_eq!(p.missing(true), None);
    }
}
