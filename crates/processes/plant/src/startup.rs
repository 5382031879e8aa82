//! When the plant may start its loop, pure: a controller writes commands, something reads the
//! samples, and (when the launcher asks, `--wait-supervisor`) a supervisor subscribes to the
//! cycle records, so that no cycle is published into the void. The shell counts the peers and
//! asks; the answer names what is still missing, for the time-out's message.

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
