//! The controller's side of the loop, whole but for the wait: [`ControllerDriver::serve`] owns
//! what happens to sample k once it is in — admit it (right layout, not a repeat), follow the
//! incumbent when this source is not the active one (a standby, or a backup), step the law,
//! send the command, write the status (its board for standbys, its ring for monitors), and the
//! swap bookkeeping that waits until the command is out. How the controller waits for the
//! sample (spin, hybrid, event; a plant that went away) is the process's; in one thread the
//! plant's wait is the controller's turn ([`crate::simulate`]).
//!
//! What the process does around it comes in through [`ControllerLinks`], each call of which
//! must keep the hard path's rules: no allocation, no lock. The process's links print only the
//! one line a follower gives up with, yield while a lockstep status ring is full, and may wake
//! the swap worker: as the loop did before there was a driver.

use crate::follow::Follow;
use crate::swap::{PendingSwap, SwapEvent};
use crate::{Admission, ControllerCycle, SetupError};
use torqueloop_config::Config;
use torqueloop_ports::{CommandTx, StatusBoardRx, StatusBoardTx};
use torqueloop_wire::{sensor_status, ControllerStatus, SensorSample};

/// How long a follower waits for the incumbent's status of the previous seq (ns).
pub const STANDBY_STATUS_WAIT_NS: u64 = 200_000;

/// The process around the controller's loop.
pub trait ControllerLinks {
    /// The time now (ns; the stamps of the command and the follower's bounded wait).
    fn now_ns(&self) -> u64;
    /// The plant names its active source in every sample (the swap-request worker reads it).
    fn active_source(&mut self, _active: u32) {}
    /// Sample `seq` is being answered.
    fn serving(&mut self, _seq: u64) {}
    /// Hands the status to the monitors; `false` if it was lost. `lockstep`: the plant waits
    /// for every command, so waiting here for room loses nothing but time.
    fn status(&mut self, _status: &ControllerStatus, _lockstep: bool) -> bool {
        true
    }
    /// A swap request whose law is built and checked, if one is waiting.
    fn swap_request(&mut self) -> Option<PendingSwap> {
        None
    }
    /// A swap took effect (or was refused) this cycle.
    fn swap_done(&mut self, _event: SwapEvent) {}
    /// The follower gave up waiting for the incumbent's status (say so, once).
    fn gave_up_following(&mut self) {}
    /// The command of this cycle is out; `cycles` sent so far.
    fn answered(&mut self, _cycles: u64) {}
}

/// The ports a controller serves a sample with.
pub struct ControllerPorts<'a, C, B, R> {
    /// Its command board.
    pub command: &'a mut C,
    /// Its status board (`Option::None`: no standby can follow it).
    pub status: &'a mut B,
    /// The sources' status boards, which a follower reads.
    pub incumbent: &'a R,
}

/// What became of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Served {
    /// Answered: the command is out.
    Answered,
    /// Not answered: another layout, a repeat of the seq just answered (a lockstep plant
    /// resends when its answer is slow), or a follower still waiting for its incumbent.
    Skipped,
}

/// The controller's loop: its cycle core, its follower state, and what it counts.
pub struct ControllerDriver {
    cycle: ControllerCycle,
    follow: Follow,
    source_id: u32,
    cycles: u64,
    publish_failures: u64,
    swaps: Vec<SwapEvent>,
    lockstep: bool,
}

impl ControllerDriver {
    /// The law of `cfg` on `rig`'s arm (checked against the paper's conditions) as source
    /// `source_id`; `standby`: flag the commands and follow the incumbent until made active.
    pub fn new(
        cfg: &Config,
        rig: &crate::Rig,
        source_id: u32,
        standby: bool,
    ) -> Result<Self, SetupError> {
        Ok(Self::with_cycle(
            ControllerCycle::new(cfg, rig, source_id, standby)?,
            standby,
        ))
    }

    /// A driver around a cycle core built elsewhere (a replay's law with the swaps it
    /// recorded); `standby` as the cycle was built.
    pub fn with_cycle(cycle: ControllerCycle, standby: bool) -> Self {
        // Room for every swap of the schedule and 1024 more, so that keeping them never
        // allocates on the hard path.
        let swaps = Vec::with_capacity(cycle.schedule_len() + 1024);
        Self {
            source_id: cycle.source_id(),
            cycle,
            follow: Follow::new(standby),
            cycles: 0,
            publish_failures: 0,
            swaps,
            lockstep: false,
        }
    }

    /// The cycle core (its law, its conditions).
    pub fn cycle(&self) -> &ControllerCycle {
        &self.cycle
    }
    /// Commands sent.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }
    /// Commands or statuses that could not be sent.
    pub fn publish_failures(&self) -> u64 {
        self.publish_failures
    }
    /// Times θ̂ was taken from the incumbent.
    pub fn estimate_syncs(&self) -> u64 {
        self.follow.estimate_syncs()
    }
    /// The swaps carried out, in order (the first [`Vec::capacity`] of them).
    pub fn swaps(&self) -> &[SwapEvent] {
        &self.swaps
    }
    /// Whether the last sample served came from a lockstep plant.
    pub fn lockstep(&self) -> bool {
        self.lockstep
    }

    /// Serves sample k, received at `receive_ns`. Allocates nothing, locks nothing, prints
    /// nothing.
    pub fn serve<C, B, R, L>(
        &mut self,
        sample: &SensorSample,
        receive_ns: u64,
        ports: ControllerPorts<'_, C, B, R>,
        links: &mut L,
    ) -> Served
    where
        C: CommandTx,
        B: StatusBoardTx,
        R: StatusBoardRx,
        L: ControllerLinks,
    {
        self.lockstep = sample.status & sensor_status::LOCKSTEP != 0;
        // Step 1: a sample of another layout, or a repeat, is not answered.
        let missed_sample = match self.cycle.admit(sample) {
            Admission::Answer { missed } => missed,
            Admission::WrongLayout | Admission::WrongArm | Admission::Repeat => {
                return Served::Skipped
            }
        };
        let active = sample.active_source;
        links.active_source(active);
        if active != self.source_id
            && !self.follow_incumbent(sample, missed_sample, ports.incumbent, links)
        {
            return Served::Skipped;
        }
        links.serving(sample.seq);
        // Step 2: the law's step, the command and the status.
        let (cmd, status) = self.cycle.step(sample, receive_ns, || links.now_ns());
        self.publish_failures += u64::from(!ports.command.publish(&cmd));
        ports.status.publish(&status);
        self.publish_failures += u64::from(!links.status(&status, self.lockstep));
        // Step 4: swap bookkeeping waits until the command is out (handing the event on may
        // wake a thread; preparing the next swap touches a cold law).
        if let Some(e) = self.cycle.after_send(|| links.swap_request()) {
            if self.swaps.len() < self.swaps.capacity() {
                self.swaps.push(e);
            }
            links.swap_done(e);
        }
        self.cycles += 1;
        links.answered(self.cycles);
        Served::Answered
    }

    /// Not the active source: keep the estimate the incumbent's (a missed sample would leave
    /// this law one adaptation step behind). Its θ̂ before step k is in its status of k − 1, on
    /// its status board (two entries by parity: still there while the incumbent computes k).
    /// Whether to answer sample k.
    fn follow_incumbent<R: StatusBoardRx, L: ControllerLinks>(
        &mut self,
        sample: &SensorSample,
        missed_sample: bool,
        incumbent: &R,
        links: &mut L,
    ) -> bool {
        let active = sample.active_source;
        let want = sample.seq.wrapping_sub(1);
        let mut previous = incumbent.of(active, want);
        if self.follow.needs_status(missed_sample) {
            // The incumbent writes its status for k − 1 just after its command, so it may trail
            // sample k by a few µs: while its k − 2 is there and k − 1 is not, look again
            // briefly before giving up on this seq (a lockstep plant sends the sample again).
            let look_until = links.now_ns() + STANDBY_STATUS_WAIT_NS;
            while previous.is_none()
                && incumbent.of(active, want.wrapping_sub(1)).is_some()
                && links.now_ns() < look_until
            {
                std::hint::spin_loop();
                previous = incumbent.of(active, want);
            }
        }
        // An estimate of another shape (a law for another arm) is no estimate to take.
        let previous = previous.filter(|st| self.cycle.takes_estimate_of(st));
        let followed = self.follow.on_sample(previous.as_ref());
        if let Some(theta_hat) = followed.adopt {
            self.cycle.adopt_estimate(&theta_hat);
        }
        if followed.gave_up {
            links.gave_up_following();
        }
        followed.answer
    }
}
