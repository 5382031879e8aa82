//! Following the incumbent, pure: a controller that is not the plant's active source (a
//! standby, or a backup after a handover) keeps its estimate the active one's, so that both
//! laws compute on the same state and a handover or fallback is bumpless. It takes θ̂ from the
//! incumbent's status of seq k − 1 when it computes k, first at start (a standby answers only
//! after that, or after [`Follow::GIVE_UP_SAMPLES`] samples without the incumbent's status) and
//! again after any sample it missed. No I/O: the shell reads the status board and passes what
//! it found.

use torqueloop_wire::{ControllerStatus, MAX_PARAMS};

/// What to do with sample k as a follower.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Followed {
    /// Take this θ̂ before stepping (the incumbent's after k − 1; the shell found its status
    /// of the follower's own shape).
    pub adopt: Option<[f64; MAX_PARAMS]>,
    /// Answer sample k (else skip it).
    pub answer: bool,
    /// It just gave up waiting for the incumbent's status (say so once).
    pub gave_up: bool,
}

/// The follower's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Follow {
    synced: bool,
    answers: bool,
    unsynced_samples: u32,
    estimate_syncs: u64,
}

impl Follow {
    /// A standby that has seen this many samples without the incumbent's status starts from
    /// its configured estimate.
    pub const GIVE_UP_SAMPLES: u32 = 400;

    /// A standby starts unsynced and silent; any other controller synced and answering.
    pub fn new(standby: bool) -> Self {
        Self {
            synced: !standby,
            answers: !standby,
            unsynced_samples: 0,
            estimate_syncs: 0,
        }
    }

    /// Whether sample k needs the incumbent's status (so the shell looks for it, briefly
    /// waiting if it trails): not synced yet, or a sample was `missed`.
    pub fn needs_status(&mut self, missed: bool) -> bool {
        if missed {
            self.synced = false;
        }
        !self.synced
    }

    /// Sample k as a follower, with the incumbent's status of k − 1 if the shell found it.
    pub fn on_sample(&mut self, previous: Option<&ControllerStatus>) -> Followed {
        let mut out = Followed {
            adopt: None,
            answer: true,
            gave_up: false,
        };
        if !self.synced {
            match previous {
                Some(st) => {
                    out.adopt = Some(st.theta_hat);
                    self.synced = true;
                    self.answers = true;
                    self.estimate_syncs += 1;
                    self.unsynced_samples = 0;
                }
                None if self.unsynced_samples == Self::GIVE_UP_SAMPLES && !self.answers => {
                    self.answers = true;
                    self.synced = true;
                    out.gave_up = true;
                }
                None => self.unsynced_samples = self.unsynced_samples.saturating_add(1),
            }
        }
        // Once its estimate has been the incumbent's (or it waited long enough) it answers
        // every sample, from its own estimate where it could not follow, so that as a backup it
        // is there when the active one is not.
        out.answer = self.synced || self.answers;
        out
    }

    /// Times θ̂ was taken from the incumbent.
    pub fn estimate_syncs(&self) -> u64 {
        self.estimate_syncs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(theta: f64) -> ControllerStatus {
        ControllerStatus {
            dof: 2,
            params: 7,
            theta_hat: [theta; MAX_PARAMS],
            ..Default::default()
        }
    }

    #[test]
    fn a_standby_stays_silent_until_it_took_the_incumbents_estimate() {
        let mut f = Follow::new(true);
        assert!(f.needs_status(false));
        assert!(!f.on_sample(None).answer);
        let got = f.on_sample(Some(&status(2.0)));
        assert_eq!((got.adopt, got.answer), (Some([2.0; MAX_PARAMS]), true));
        assert!(!f.needs_status(false), "synced: its own law keeps up");
        assert_eq!(f.on_sample(None).adopt, None);
        assert_eq!(f.estimate_syncs(), 1);
    }

    #[test]
    fn a_missed_sample_resyncs_and_a_synced_follower_answers_even_without_a_status() {
        let mut f = Follow::new(true);
        f.on_sample(Some(&status(1.0)));
        assert!(f.needs_status(true), "a gap: one adaptation step behind");
        let out = f.on_sample(None);
        assert!(
            out.answer && out.adopt.is_none(),
            "a backup answers from its own estimate"
        );
        assert!(f.needs_status(false));
        assert_eq!(
            f.on_sample(Some(&status(3.0))).adopt,
            Some([3.0; MAX_PARAMS])
        );
        assert_eq!(f.estimate_syncs(), 2);
    }

    #[test]
    fn a_standby_without_an_incumbent_gives_up_once_and_answers() {
        let mut f = Follow::new(true);
        for _ in 0..Follow::GIVE_UP_SAMPLES {
            f.needs_status(false);
            assert!(!f.on_sample(None).answer);
        }
        f.needs_status(false);
        let out = f.on_sample(None);
        assert!(out.answer && out.gave_up);
        assert!(!f.needs_status(false));
        assert!(!f.on_sample(None).gave_up, "said once");
        let active = Follow::new(false);
        assert!(active.synced && active.answers);
    }
}
