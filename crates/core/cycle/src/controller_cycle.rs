//! The controller's side of one cycle, pure: no IPC, no clock.
//!
//! The order is owned here, once, for `simulate()` and the controller process alike:
//!
//! 1. [`ControllerCycle::admit`]: is sample k one to answer (right layout, not a repeat of the
//!    seq just answered)? It also notes a gap in the seqs (a sample missed);
//! 2. [`ControllerCycle::step`]: the law's step on the sample (through the swapper, so a swap
//!    due at k takes effect on k): the [`TorqueCommand`] and [`ControllerStatus`] for k;
//! 3. (the caller sends the command);
//! 4. [`ControllerCycle::after_send`]: swap bookkeeping that waits until the command is out —
//!    the swap's event, a new request taken, the schedule fed, the next swap prepared.
//!
//! Nothing here allocates; step 2 costs the law's step (45–190 ns, docs/benchmarks.md).

use crate::rig::{Joints, Rig};
use crate::swap::{feed, PendingSwap, SwapEvent, Swapper};
use crate::{ControllerCore, SetupError};
use torqueloop_board::Measurement;
use torqueloop_config::Config;
use torqueloop_wire::{
    command_flags, ControllerStatus, SensorSample, TorqueCommand, LAYOUT_VERSION,
};

/// What [`ControllerCycle::admit`] says of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Answer it; `missed` when seqs were skipped since the last sample seen.
    Answer {
        /// A sample (or more) was missed before this one.
        missed: bool,
    },
    /// Another layout version: ignored.
    WrongLayout,
    /// A sample of an arm with another number of joints than the law's: ignored.
    WrongArm,
    /// The seq just answered, sent again (a lockstep plant resends when its answer is slow):
    /// the law steps once per seq.
    Repeat,
}

/// The controller's cycle: its law (inside the swapper's reach), its identity on the wire,
/// and the seqs it has seen and answered.
pub struct ControllerCycle {
    core: ControllerCore,
    swapper: Swapper,
    schedule: Vec<PendingSwap>,
    next_swap: usize,
    source_id: u32,
    flags: u32,
    last_answered: Option<u64>,
    last_seen: Option<u64>,
    pending_event: Option<SwapEvent>,
}

impl ControllerCycle {
    /// The law of `cfg` on `rig`'s arm with its `[[swap]]` schedule, answering as
    /// `source_id` (its commands flagged `STANDBY` if `standby`).
    pub fn new(cfg: &Config, rig: &Rig, source_id: u32, standby: bool) -> Result<Self, SetupError> {
        let schedule = crate::swap::scheduled_swaps(cfg, rig).map_err(Box::new)?;
        Self::with_schedule(cfg, rig, source_id, standby, schedule)
    }

    /// The law of `cfg` swapping by `schedule` (in seq order) instead of its `[[swap]]`
    /// entries: a replay of a recorded run ([`crate::swap::recorded_swaps`]).
    pub fn with_schedule(
        cfg: &Config,
        rig: &Rig,
        source_id: u32,
        standby: bool,
        schedule: Vec<PendingSwap>,
    ) -> Result<Self, SetupError> {
        Ok(Self {
            core: ControllerCore::new(cfg, rig)?,
            swapper: Swapper::default(),
            schedule,
            next_swap: 0,
            source_id,
            flags: if standby { command_flags::STANDBY } else { 0 },
            last_answered: None,
            last_seen: None,
            pending_event: None,
        })
    }

    /// Step 1: whether to answer `sample`.
    pub fn admit(&mut self, sample: &SensorSample) -> Admission {
        if sample.layout_version != LAYOUT_VERSION {
            return Admission::WrongLayout;
        }
        if sample.dof as usize != self.core.dof() {
            return Admission::WrongArm;
        }
        if self.last_answered == Some(sample.seq) {
            return Admission::Repeat;
        }
        let missed = self.last_seen.is_some_and(|s| sample.seq > s + 1);
        self.last_seen = Some(sample.seq);
        Admission::Answer { missed }
    }

    /// Step 2: the law's step on `sample`, received at `receive_ns`; `send_ns` is stamped
    /// into the command as the caller is about to send it. Returns the command and the status.
    pub fn step(
        &mut self,
        sample: &SensorSample,
        receive_ns: u64,
        send_ns: impl FnOnce() -> u64,
    ) -> (TorqueCommand, ControllerStatus) {
        // admit() checked the arm's joints; entries beyond them are not read.
        let m = Measurement {
            q: Joints::from(sample.q),
            dq: Joints::from(sample.dq),
        };
        // A swap scheduled for the very first cycles is offered here; later ones are taken
        // after the previous cycle's command went out.
        feed(&mut self.swapper, &self.schedule, &mut self.next_swap);
        let (step, event) = self.swapper.step(&mut self.core, sample.seq, &m);
        self.pending_event = event;
        let variant = u32::from(self.core.law().variant().wire_id());
        let theta_hat = self.core.law().estimate();
        let (dof, params) = (self.core.dof() as u32, self.core.params() as u32);
        let send_ns = send_ns();
        let cmd = TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id: self.source_id,
            seq: sample.seq,
            variant,
            flags: self.flags,
            receive_ns,
            send_ns,
            dof,
            params,
            u: step.u.into(),
            theta_hat,
        };
        let status = ControllerStatus {
            layout_version: LAYOUT_VERSION,
            variant,
            seq: sample.seq,
            source_id: self.source_id,
            gap: self.last_answered.map_or(0, |last| {
                u32::try_from(sample.seq.saturating_sub(last)).unwrap_or(u32::MAX)
            }),
            compute_ns: send_ns.saturating_sub(receive_ns),
            dof,
            params,
            error: step.error.into(),
            u: cmd.u,
            theta_hat,
        };
        self.last_answered = Some(sample.seq);
        (cmd, status)
    }

    /// Step 4, once the command is out: the swap this cycle completed (if any); when no swap
    /// is in progress, the next request (`next_request` is asked only then, so a request
    /// waits in its channel while one is); the schedule fed, and the next cycle's swap
    /// prepared.
    pub fn after_send(
        &mut self,
        next_request: impl FnOnce() -> Option<PendingSwap>,
    ) -> Option<SwapEvent> {
        let event = self
            .pending_event
            .take()
            .or_else(|| self.swapper.finish(&self.core));
        if !self.swapper.busy() {
            if let Some(r) = next_request() {
                self.swapper.offer(r);
            }
        }
        feed(&mut self.swapper, &self.schedule, &mut self.next_swap);
        if let Some(seq) = self.last_answered {
            self.swapper.prepare(&self.core, seq + 1);
        }
        event
    }

    /// The command source this cycle answers as.
    pub fn source_id(&self) -> u32 {
        self.source_id
    }

    /// The scheduled swaps (checked at start-up).
    pub fn schedule_len(&self) -> usize {
        self.schedule.len()
    }

    /// Takes `theta_hat` as the law's estimate (a standby following the incumbent).
    /// `theta_hat` holds the first P entries of a wire vector (a status of the same arm).
    pub fn adopt_estimate(&mut self, theta_hat: &[f64]) {
        self.core.law_mut().adopt_estimate(theta_hat);
    }

    /// Whether `status` carries an estimate this law can take: its arm's joints and its
    /// parameter count.
    pub fn takes_estimate_of(&self, status: &ControllerStatus) -> bool {
        status.dof as usize == self.core.dof() && status.params as usize == self.core.params()
    }

    /// The law and its set-up.
    pub fn core(&self) -> &ControllerCore {
        &self.core
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u64) -> SensorSample {
        SensorSample {
            layout_version: LAYOUT_VERSION,
            seq,
            dof: 2,
            q: padded(&[0.1, -0.2]),
            ..Default::default()
        }
    }

    use torqueloop_wire::{padded, used};

    #[test]
    fn each_seq_is_answered_once_and_gaps_and_foreign_layouts_are_noticed() {
        let cfg = Config::builtin(&[]).unwrap();
        let rig = Rig::of(&cfg).unwrap();
        let mut c = ControllerCycle::new(&cfg, &rig, 7, true).unwrap();
        assert_eq!(c.admit(&sample(0)), Admission::Answer { missed: false });
        let (cmd, st) = c.step(&sample(0), 100, || 250);
        assert_eq!(
            (cmd.seq, cmd.source_id, cmd.flags),
            (0, 7, command_flags::STANDBY)
        );
        assert_eq!(
            (st.compute_ns, cmd.receive_ns, cmd.send_ns),
            (150, 100, 250)
        );
        assert!(cmd.u.iter().all(|u| u.is_finite()));
        assert_eq!(c.admit(&sample(0)), Admission::Repeat);
        assert_eq!(st.gap, 0, "the first step follows no other");
        assert_eq!(c.admit(&sample(3)), Admission::Answer { missed: true });
        let (_, st) = c.step(&sample(3), 300, || 400);
        assert_eq!(st.gap, 3, "seqs 1 and 2 were never stepped on");
        let mut old = sample(4);
        old.layout_version = 1;
        assert_eq!(c.admit(&old), Admission::WrongLayout);
        let mut other_arm = sample(4);
        other_arm.dof = 6;
        assert_eq!(c.admit(&other_arm), Admission::WrongArm);
        assert_eq!((cmd.dof, cmd.params, st.dof, st.params), (2, 7, 2, 7));
        assert!(c.after_send(|| None).is_none());
    }

    #[test]
    fn a_step_is_the_cores_step_bit_for_bit() {
        let cfg = Config::builtin(&[]).unwrap();
        let rig = Rig::of(&cfg).unwrap();
        let mut c = ControllerCycle::new(&cfg, &rig, 1, false).unwrap();
        let mut core = ControllerCore::new(&cfg, &rig).unwrap();
        for seq in 0..50 {
            let s = sample(seq);
            let (cmd, _) = c.step(&s, 0, || 0);
            let m = Measurement {
                q: Joints::from(s.q),
                dq: Joints::from(s.dq),
            };
            let direct = core.step(seq, &m);
            assert_eq!(used(&cmd.u, cmd.dof), &direct.u.as_slice()[..2]);
            c.after_send(|| None);
        }
    }
}
