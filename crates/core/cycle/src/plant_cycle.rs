//! The plant's side of one cycle, pure: no IPC, no clock.
//!
//! The cycle's order is owned here, once, for `simulate()` and the plant process alike:
//!
//! 1. [`PlantCycle::measure`]: sample the encoders; the [`SensorSample`] for seq k;
//! 2. (the caller collects commands until its deadline and picks the valid one: [`judge`],
//!    the plant's source rules);
//! 3. [`PlantCycle::finish`]: hold the last torque or go to safe torque ([`TorqueHold`]), write
//!    the DAC, integrate the arm over the period, and record the cycle ([`CycleSample`] for the
//!    figures, [`CycleRecord`] for the supervisor).
//!
//! Nothing here allocates: a cycle is a few hundred floating-point operations (the arm's RK4
//! sub-steps dominate, 1–2 µs).

use crate::rig::{Joints, Rig, JOINTS};
use crate::{control_instant, record, CycleSample, PlantCore};
use torqueloop_board::Measurement;
use torqueloop_config::{Config, RunMode};
use torqueloop_control::SinusoidTrajectory;
use torqueloop_wire::{
    cycle_flags, padded, reject_reason, sensor_status, used, CycleRecord, SensorSample,
    TorqueCommand, LAYOUT_VERSION, MAX_JOINTS, MAX_PARAMS,
};

/// Why a command is refused, as [`reject_reason`] bits; 0 if it is valid for `seq` from
/// `active_source`. A command for an earlier seq came too late (`LATE`); one for a later seq
/// is ahead of this cycle (`AHEAD`); one computed for an arm of another `dof` than the plant's,
/// or claiming more parameters than the wire holds, is of another shape (`SHAPE`).
pub fn judge(cmd: &TorqueCommand, seq: u64, active_source: u32, dof: u32) -> u32 {
    let mut why = 0;
    if cmd.layout_version != LAYOUT_VERSION {
        why |= reject_reason::VERSION;
    }
    if cmd.dof != dof || cmd.params as usize > MAX_PARAMS {
        why |= reject_reason::SHAPE;
    }
    if cmd.source_id != active_source {
        why |= reject_reason::FOREIGN;
    }
    if cmd.seq < seq {
        why |= reject_reason::LATE;
    } else if cmd.seq > seq {
        why |= reject_reason::AHEAD;
    }
    if !used(&cmd.u, dof).iter().all(|x| x.is_finite()) {
        why |= reject_reason::NON_FINITE;
    }
    why
}

/// The board's hold/safe-torque logic.
#[derive(Debug, Clone)]
pub struct TorqueHold {
    hold_periods: u32,
    held: u32,
    last_u: [f64; MAX_JOINTS],
    last_theta_hat: [f64; MAX_PARAMS],
    last_params: u32,
}

/// What [`TorqueHold::next`] decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// u to write (the arm's first `dof` entries).
    pub u: [f64; MAX_JOINTS],
    /// θ̂ to record.
    pub theta_hat: [f64; MAX_PARAMS],
    /// The entries of `theta_hat` in use.
    pub params: u32,
    /// [`cycle_flags`] bits: APPLIED, HELD or SAFE_TORQUE.
    pub flags: u32,
}

impl TorqueHold {
    /// Hold for `hold_periods`, starting from zero torque.
    pub fn new(hold_periods: u32) -> Self {
        Self {
            hold_periods,
            held: hold_periods,
            last_u: [0.0; MAX_JOINTS],
            last_theta_hat: [0.0; MAX_PARAMS],
            last_params: 0,
        }
    }

    /// The torque for this cycle given the valid command, if one came.
    pub fn next(&mut self, valid: Option<&TorqueCommand>) -> Decision {
        match valid {
            Some(cmd) => {
                self.held = 0;
                self.last_u = cmd.u;
                // Only the entries the command uses: what lies beyond is a client's to leave.
                self.last_theta_hat = padded(used(&cmd.theta_hat, cmd.params));
                self.last_params = cmd.params;
                Decision {
                    u: cmd.u,
                    theta_hat: self.last_theta_hat,
                    params: cmd.params,
                    flags: cycle_flags::APPLIED,
                }
            }
            None if self.held < self.hold_periods => {
                self.held += 1;
                Decision {
                    u: self.last_u,
                    theta_hat: self.last_theta_hat,
                    params: self.last_params,
                    flags: cycle_flags::HELD,
                }
            }
            None => {
                self.last_u = [0.0; MAX_JOINTS];
                Decision {
                    u: [0.0; MAX_JOINTS],
                    theta_hat: self.last_theta_hat,
                    params: self.last_params,
                    flags: cycle_flags::SAFE_TORQUE,
                }
            }
        }
    }
}

/// What the command collection of a cycle decided: the input of [`PlantCycle::finish`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Verdict {
    /// The valid command to apply, if one came by the deadline.
    pub valid: Option<TorqueCommand>,
    /// The source active when no command was applied (named in the record).
    pub active_source: u32,
    /// [`reject_reason`] bits of the commands refused this cycle.
    pub rejected: u32,
    /// Commands refused this cycle.
    pub rejected_count: u32,
    /// Commands from standby or backup sources this cycle (not applied, not refused).
    pub standby: u32,
    /// [`cycle_flags::HANDOVER`] or [`cycle_flags::FALLBACK`] when the source changed.
    pub source_change: u32,
}

/// When things happened in the cycle (CLOCK_MONOTONIC ns; lockstep: simulated tick).
#[derive(Debug, Clone, Copy, Default)]
pub struct Stamps {
    /// The tick the cycle belongs to.
    pub ideal_tick_ns: u64,
    /// When the plant woke for it.
    pub actual_tick_ns: u64,
    /// When sample k went out.
    pub sample_publish_ns: u64,
    /// When the applied command arrived (0: none).
    pub command_arrival_ns: u64,
}

/// One finished cycle.
#[derive(Debug, Clone, Copy)]
pub struct PlantStep {
    /// For the supervisor.
    pub record: CycleRecord,
    /// For the figures (trajectory.csv).
    pub sample: CycleSample,
}

/// The plant's cycle: board, arm, hold logic and the reference the figures are measured
/// against.
#[derive(Debug, Clone)]
pub struct PlantCycle {
    core: PlantCore,
    hold: TorqueHold,
    trajectory: SinusoidTrajectory<JOINTS>,
    period_s: f64,
    lockstep: bool,
    /// Sensor status of the next sample (what the last cycle did).
    status: u32,
    measurement: Option<Measurement<JOINTS>>,
}

impl PlantCycle {
    /// The board of `cfg` in front of `rig`'s arm, at its initial state.
    pub fn new(cfg: &Config, rig: &Rig) -> Self {
        let lockstep = cfg.plant.mode == RunMode::Lockstep;
        Self {
            core: PlantCore::new(cfg, rig),
            hold: TorqueHold::new(cfg.board.hold_periods),
            trajectory: *rig.trajectory(),
            period_s: cfg.r#loop.period_s,
            lockstep,
            status: if lockstep { sensor_status::LOCKSTEP } else { 0 },
            measurement: None,
        }
    }

    /// Step 1: samples the encoders for seq `seq` (tick `sample_time_ns`) and returns the
    /// sample to publish, naming `active_source`; `publish_ns` is the caller's to stamp.
    pub fn measure(&mut self, seq: u64, sample_time_ns: u64, active_source: u32) -> SensorSample {
        let m = self.core.sample();
        self.measurement = Some(m);
        SensorSample {
            layout_version: LAYOUT_VERSION,
            status: self.status,
            seq,
            sample_time_ns,
            publish_ns: 0,
            active_source,
            dof: self.core.dof() as u32,
            q: m.q.into(),
            dq: m.dq.into(),
        }
    }

    /// Step 3: applies what `verdict` decided for seq `seq` (the valid command, or the hold /
    /// safe torque without one), integrates the arm over the period, and records the cycle.
    pub fn finish(&mut self, seq: u64, verdict: &Verdict, stamps: Stamps) -> PlantStep {
        let m = self
            .measurement
            .take()
            .unwrap_or_else(|| self.core.sample());
        let valid = verdict.valid.as_ref();
        let mut flags = verdict.source_change;
        if self.lockstep {
            flags |= cycle_flags::LOCKSTEP;
        }
        if valid.is_none() {
            flags |= cycle_flags::DEADLINE_MISSED;
        }
        let decision = self.hold.next(valid);
        flags |= decision.flags;
        self.status = if self.lockstep {
            sensor_status::LOCKSTEP
        } else {
            0
        };
        if decision.flags & cycle_flags::SAFE_TORQUE != 0 {
            self.status |= sensor_status::SAFE_TORQUE;
        }
        if decision.flags & cycle_flags::HELD != 0 {
            self.status |= sensor_status::HELD;
        }
        let dof = self.core.dof();
        // Only the arm's joints reach the drives; the rest of a wire vector is not read.
        let mut u = Joints::zeros();
        u.as_mut_slice()[..dof].copy_from_slice(&decision.u[..dof]);
        let drive = self.core.apply(&u);
        let t = control_instant(seq, self.period_s);
        let sample = record(
            seq,
            t,
            &m,
            &self.trajectory.at_joints(t, dof).q,
            &u,
            &drive,
            used(&decision.theta_hat, decision.params),
            (dof, self.core.params()),
        );
        let record = CycleRecord {
            layout_version: LAYOUT_VERSION,
            flags,
            seq,
            ideal_tick_ns: stamps.ideal_tick_ns,
            actual_tick_ns: stamps.actual_tick_ns,
            sample_publish_ns: stamps.sample_publish_ns,
            command_arrival_ns: stamps.command_arrival_ns,
            controller_receive_ns: valid.map_or(0, |c| c.receive_ns),
            controller_send_ns: valid.map_or(0, |c| c.send_ns),
            active_source: valid.map_or(verdict.active_source, |c| c.source_id),
            variant: valid.map_or(u32::MAX, |c| c.variant),
            rejected: verdict.rejected,
            rejected_count: verdict.rejected_count,
            saturated: drive.saturated,
            standby_commands: verdict.standby,
            dof: sample.dof,
            params: decision.params,
            q: sample.q,
            error: sample.error,
            u: sample.u,
            tau: sample.tau,
            theta_hat: decision.theta_hat,
        };
        PlantStep { record, sample }
    }

    /// The torque the drives get when the plant stops: zero, through the board.
    pub fn stop_torque(&self) -> [f64; MAX_JOINTS] {
        self.core.drive(&Joints::zeros()).tau.into()
    }

    /// The arm's joints, as the wire counts them.
    pub fn dof(&self) -> u32 {
        self.core.dof() as u32
    }

    /// The board and arm.
    pub fn core(&self) -> &PlantCore {
        &self.core
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(seq: u64, source: u32, u: [f64; 2]) -> TorqueCommand {
        TorqueCommand {
            layout_version: LAYOUT_VERSION,
            source_id: source,
            seq,
            dof: 2,
            params: 7,
            u: padded(&u),
            ..Default::default()
        }
    }

    #[test]
    fn judge_refuses_each_kind_of_bad_command() {
        assert_eq!(judge(&cmd(5, 1, [1.0, 2.0]), 5, 1, 2), 0);
        assert_eq!(judge(&cmd(4, 1, [1.0, 2.0]), 5, 1, 2), reject_reason::LATE);
        assert_eq!(judge(&cmd(6, 1, [1.0, 2.0]), 5, 1, 2), reject_reason::AHEAD);
        assert_eq!(
            judge(&cmd(5, 2, [1.0, 2.0]), 5, 1, 2),
            reject_reason::FOREIGN
        );
        assert_eq!(
            judge(&cmd(5, 1, [f64::NAN, 2.0]), 5, 1, 2),
            reject_reason::NON_FINITE
        );
        assert_eq!(
            judge(&cmd(5, 1, [0.0, f64::INFINITY]), 5, 1, 2),
            reject_reason::NON_FINITE
        );
        let mut old = cmd(5, 1, [0.0; 2]);
        old.layout_version = 0;
        assert_eq!(judge(&old, 5, 1, 2), reject_reason::VERSION);
        assert_eq!(
            judge(&cmd(5, 1, [1.0, 2.0]), 5, 1, 6),
            reject_reason::SHAPE,
            "a command for a 2-joint arm is refused by a 6-joint plant"
        );
        let mut wide = cmd(5, 1, [1.0, 2.0]);
        wide.params = 89;
        assert_eq!(judge(&wide, 5, 1, 2), reject_reason::SHAPE);
        let mut beyond = cmd(5, 1, [1.0, 2.0]);
        beyond.u[2] = f64::NAN;
        assert_eq!(
            judge(&beyond, 5, 1, 2),
            0,
            "entries beyond dof carry nothing"
        );
    }

    #[test]
    fn hold_then_safe_torque_then_rearm() {
        let mut hold = TorqueHold::new(2);
        assert_eq!(
            hold.next(None).flags,
            cycle_flags::SAFE_TORQUE,
            "nothing to hold at start"
        );
        let good = cmd(0, 1, [10.0, -1.0]);
        assert_eq!(hold.next(Some(&good)).u[..2], [10.0, -1.0]);
        let d1 = hold.next(None);
        let d2 = hold.next(None);
        let d3 = hold.next(None);
        assert_eq!(
            (d1.flags, &d1.u[..2]),
            (cycle_flags::HELD, &[10.0, -1.0][..])
        );
        assert_eq!(
            (d2.flags, &d2.u[..2]),
            (cycle_flags::HELD, &[10.0, -1.0][..])
        );
        assert_eq!(
            (d3.flags, d3.u),
            (cycle_flags::SAFE_TORQUE, [0.0; MAX_JOINTS])
        );
        let again = cmd(9, 1, [3.0, 3.0]);
        assert_eq!(
            hold.next(Some(&again)).flags,
            cycle_flags::APPLIED,
            "a valid command re-arms"
        );
        assert_eq!(hold.next(None).u[..2], [3.0, 3.0]);
        // What a command leaves beyond its `params` is not recorded.
        let mut estimate = cmd(10, 1, [0.0, 0.0]);
        estimate.params = 2;
        estimate.theta_hat[..3].copy_from_slice(&[1.0, 2.0, 9.0]);
        let d = hold.next(Some(&estimate));
        assert_eq!((d.params, &d.theta_hat[..3]), (2, &[1.0, 2.0, 0.0][..]));
    }

    fn cfg(extra: &[&str]) -> Config {
        let set: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        Config::builtin(&set).unwrap()
    }

    #[test]
    fn a_cycle_measures_then_applies_and_records_in_that_order() {
        let c = cfg(&["plant.mode=lockstep"]);
        let mut p = PlantCycle::new(&c, &Rig::of(&c).unwrap());
        let s0 = p.measure(0, 0, 1);
        assert_eq!((s0.seq, s0.status), (0, sensor_status::LOCKSTEP));
        let verdict = Verdict {
            valid: Some(TorqueCommand {
                variant: 3,
                ..cmd(0, 1, [50.0, 5.0])
            }),
            active_source: 1,
            ..Default::default()
        };
        let step = p.finish(0, &verdict, Stamps::default());
        assert_eq!(
            step.record.flags,
            cycle_flags::LOCKSTEP | cycle_flags::APPLIED
        );
        assert_eq!(step.record.variant, 3);
        assert_eq!(step.sample.u[..2], [50.0, 5.0]);
        assert_eq!(
            step.record.q, s0.q,
            "the record holds the q the sample carried"
        );
        // The torque moved the arm before the next sample.
        let s1 = p.measure(1, 2_500_000, 1);
        assert_ne!(s1.q, s0.q);
    }

    #[test]
    fn missing_commands_hold_then_go_safe_and_the_next_sample_says_so() {
        let c = cfg(&["board.hold_periods=1"]);
        let mut p = PlantCycle::new(&c, &Rig::of(&c).unwrap());
        let _ = p.measure(0, 0, 1);
        let ok = Verdict {
            valid: Some(cmd(0, 1, [20.0, 2.0])),
            active_source: 1,
            ..Default::default()
        };
        p.finish(0, &ok, Stamps::default());
        let none = Verdict {
            active_source: 1,
            rejected: reject_reason::FOREIGN,
            rejected_count: 1,
            ..Default::default()
        };
        let _ = p.measure(1, 0, 1);
        let held = p.finish(1, &none, Stamps::default());
        assert_eq!(
            held.record.flags,
            cycle_flags::DEADLINE_MISSED | cycle_flags::HELD
        );
        assert_eq!(held.sample.u[..2], [20.0, 2.0]);
        assert_eq!(held.record.variant, u32::MAX);
        assert_eq!(held.record.rejected, reject_reason::FOREIGN);
        assert_eq!(p.measure(2, 0, 1).status, sensor_status::HELD);
        let safe = p.finish(2, &none, Stamps::default());
        assert_eq!(
            safe.record.flags,
            cycle_flags::DEADLINE_MISSED | cycle_flags::SAFE_TORQUE
        );
        assert_eq!(safe.sample.u[..2], [0.0, 0.0]);
        assert_eq!(p.measure(3, 0, 1).status, sensor_status::SAFE_TORQUE);
        assert_eq!(p.stop_torque(), [0.0; MAX_JOINTS]);
    }
}
